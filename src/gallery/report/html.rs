//! index.html: the page that shows every output, the representatives' rows (their anchors are
//! the gallery thumbnails' links), best view, timings and influence.

use super::*;

pub(super) const STYLE: &str = "body{font-family:sans-serif;margin:2em;color:#222;max-width:1400px}\
img{max-width:100%;height:auto;border:1px solid #ddd;margin:0.5em 0}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}\
th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:left}\
td.num{text-align:right;font-variant-numeric:tabular-nums}\
th{background:#f3f3f3}.meta td:first-child{font-weight:bold}";

/// Marks the body with how many images loaded (`data-images-ok="loaded/total"`) and which did
/// not, so that a headless browser test can read the result from the dumped DOM.
pub(super) const IMAGE_CHECK: &str = "window.addEventListener('load', function () {\n\
  var images = Array.prototype.slice.call(document.images);\n\
  var failed = images.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });\n\
  document.body.setAttribute('data-images-ok', (images.length - failed.length) + '/' + images.length);\n\
  document.body.setAttribute('data-images-failed', failed.map(function (i) { return i.getAttribute('src'); }).join(' '));\n\
});";

/// `value` with `decimals` places when it is a number and a precision is known, else as it is.
pub(super) fn rounded(value: &str, decimals: Option<usize>) -> String {
    match (decimals, value.parse::<f64>()) {
        (Some(d), Ok(v)) if v.is_finite() => format!("{v:.d$}"),
        _ => value.to_owned(),
    }
}

pub(super) fn row(out: &mut String, cells: &[(&str, bool)]) {
    out.push_str("<tr>");
    for (text, numeric) in cells {
        let _ = write!(out, "{}{}</td>", if *numeric { "<td class=\"num\">" } else { "<td>" }, escape(text));
    }
    out.push_str("</tr>\n");
}

pub(super) fn header(out: &mut String, names: &[&str]) {
    out.push_str("<tr>");
    for name in names {
        let _ = write!(out, "<th>{}</th>", escape(name));
    }
    out.push_str("</tr>\n");
}

pub(super) fn index_html(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let c = &data.clustering;
    let best = data.best_view.views.get(data.best_view.index).ok_or_else(|| {
        inconsistent(path, format!("best view {} of {} viewpoints", data.best_view.index, data.best_view.views.len()))
    })?;
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>Thumbnail gallery: {}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body data-images-ok=\"pending\">\n<h1>Thumbnail gallery</h1>\n",
        escape(&data.source)
    );

    out.push_str("<table class=\"meta\">\n");
    for (name, value) in [
        ("source", data.source.clone()),
        ("device", data.device.clone()),
        ("seed", data.seed.to_string()),
        ("samples", data.samples.len().to_string()),
        ("clusters", c.sizes.len().to_string()),
        ("analysis resolution", format!("{0}×{0}", data.resolution)),
    ] {
        row(&mut out, &[(name, false), (&value, false)]);
    }
    out.push_str("</table>\n");

    // Each thumbnail of gallery.png links to its representative's row below.
    let mut map = String::from("<map name=\"gallery-map\">");
    let areas = std::iter::once((data.layout.center, 0))
        .chain(data.layout.ring.iter().map(|s| s.rect).zip(data.order.iter().copied()));
    for (r, sample) in areas {
        let _ = write!(
            map,
            "<area shape=\"rect\" coords=\"{},{},{},{}\" href=\"#sample-{sample}\" alt=\"sample {sample}\">",
            r.x,
            r.y,
            r.x + r.width,
            r.y + r.height
        );
    }
    map.push_str("</map>\n");
    let _ = write!(
        out,
        "<h2>Gallery</h2>\n<p>The default model in the centre; around it one representative per other cluster, \
         clockwise from 12 o'clock in the order of their PCA direction from the default.</p>\n\
         <img src=\"{GALLERY_PNG}\" alt=\"thumbnail gallery\" usemap=\"#gallery-map\">\n{map}\
         <h2>Clusters</h2>\n<p>One row per cluster, largest first; the bar is proportional to the cluster's size, \
         the members are ordered by distance to the cluster centre.</p>\n\
         <img src=\"{CLUSTERS_PNG}\" alt=\"cluster rows\">\n\
         <img src=\"{PCA_SVG}\" alt=\"samples in the PCA plane\">\n"
    );

    out.push_str("<h2>Representatives</h2>\n<table>\n");
    let mut columns = vec!["ring slot", "sample", "cluster", "cluster size", "start shape"];
    columns.extend(data.param_names.iter().map(String::as_str));
    columns.push("model");
    header(&mut out, &columns);
    let shown = std::iter::once(("centre".to_string(), 0))
        .chain(data.order.iter().enumerate().map(|(slot, &s)| ((slot + 1).to_string(), s)));
    for (slot, sample_index) in shown {
        let sample = data.samples.get(sample_index).ok_or_else(|| {
            inconsistent(path, format!("representative {sample_index} of {} samples", data.samples.len()))
        })?;
        let cluster = c.assignment.get(sample_index).copied().ok_or_else(|| {
            inconsistent(path, format!("sample {sample_index} has no cluster ({} assignments)", c.assignment.len()))
        })?;
        let size = c.sizes.get(cluster).copied().ok_or_else(|| {
            inconsistent(path, format!("sample {sample_index} is in cluster {cluster} of {}", c.sizes.len()))
        })?;
        let (index, cluster, size) = (sample.index.to_string(), cluster.to_string(), size.to_string());
        let mut cells =
            vec![(slot.as_str(), false), (&index, true), (&cluster, true), (&size, true), (&sample.start_shape, false)];
        let shown: Vec<String> = sample.params.iter().zip(&data.param_decimals).map(|(p, d)| rounded(p, *d)).collect();
        cells.extend(shown.iter().map(|p| (p.as_str(), true)));
        // The row is the representative's anchor; its model is linked in the last cell.
        let mut cells_html = String::new();
        row(&mut cells_html, &cells);
        let model = if data.models.iter().any(|(i, _)| *i == sample_index) {
            format!("<td><a href=\"{MODELS_DIR}/{0}\">{0}</a></td>", model_name(sample_index))
        } else {
            "<td></td>".to_owned()
        };
        let cells_html = cells_html.trim_end().trim_start_matches("<tr>").trim_end_matches("</tr>");
        let _ = writeln!(out, "<tr id=\"sample-{sample_index}\">{cells_html}{model}</tr>");
    }
    out.push_str("</table>\n");

    let _ = write!(
        out,
        "<h2>Best view</h2>\n<img src=\"{BESTVIEW_SVG}\" alt=\"attributes and score per viewpoint\">\n<table>\n"
    );
    header(&mut out, &["index", "azimuth", "elevation", "score"]);
    row(
        &mut out,
        &[
            (&data.best_view.index.to_string(), true),
            (&format!("{}°", best.viewpoint.azimuth), true),
            (&format!("{}°", best.viewpoint.elevation), true),
            (&format!("{:.4}", best.score), true),
        ],
    );
    out.push_str("</table>\n<table>\n");
    let mut names = vec!["attribute"];
    names.extend(ATTRIBUTE_NAMES);
    header(&mut out, &names);
    for (label, values) in [("value", best.attributes.0), ("normalised", best.normalized)] {
        let texts: Vec<String> = values.iter().map(|v| format!("{v:.4}")).collect();
        let mut cells = vec![(label, false)];
        cells.extend(texts.iter().map(|t| (t.as_str(), true)));
        row(&mut out, &cells);
    }
    out.push_str("</table>\n");

    if !data.influence.is_empty() {
        out.push_str(
            "<h2>Parameter influence</h2>\n<p>The share of each attribute's variance (and of the weighted cluster \
             vector's, <i>all</i>) that a parameter explains alone: first-order sensitivity indices estimated from the \
             uniformly drawn samples, bias-corrected, so a parameter the rules never read is near 0.</p>\n",
        );
        out.push_str(&influence_svg(&data.influence));
    }

    out.push_str("<h2>Timings</h2>\n<table>\n");
    header(&mut out, &["stage", "ms"]);
    for (stage, ms) in &data.timings_ms {
        row(&mut out, &[(stage, false), (&format!("{ms:.1}"), true)]);
    }
    let total: f64 = data.timings_ms.iter().map(|(_, ms)| ms).sum();
    row(&mut out, &[("total", false), (&format!("{total:.1}"), true)]);
    out.push_str("</table>\n");

    let _ = write!(
        out,
        "<h2>Data</h2>\n<p><a href=\"{SAMPLES_CSV}\">{SAMPLES_CSV}</a> (every sample's parameters, cluster and \
         attribute vector) · <a href=\"{GALLERY_JSON}\">{GALLERY_JSON}</a> (the run record) · \
         <a href=\"{DESIGN_EXPLORER_DIR}/{DESIGN_EXPLORER_CSV}\">{DESIGN_EXPLORER_DIR}/</a> (every sample for \
         Design Explorer: <code>in:</code> parameters, <code>out:</code> attributes and cluster, one image each)</p>\n\
         <script>\n{IMAGE_CHECK}\n</script>\n</body>\n</html>\n"
    );
    Ok(out)
}
