//! The SVG outputs: pca.svg (every sample in the PCA plane), bestview.svg (attributes and score
//! per viewpoint) and the influence plot embedded in index.html.

use super::*;

pub(super) fn svg_open(out: &mut String, width: u32, height: u32, title: &str) {
    // Explicit width and height give the figure a natural size when an <img> shows it.
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\" \
         font-family=\"sans-serif\" font-size=\"12\">\n<title>{}</title>\n\
         <rect width=\"{width}\" height=\"{height}\" fill=\"#ffffff\"/>\n",
        escape(title)
    );
}

pub(super) const PCA_W: u32 = 880;
pub(super) const PCA_H: u32 = 640;
pub(super) const PCA_X0: f64 = 70.0;
pub(super) const PCA_Y0: f64 = 30.0;
pub(super) const PCA_SIDE: f64 = 560.0;

/// Fig. 5 right: every sample in the PCA plane (+y up), coloured by cluster; the
/// representatives larger and numbered by ring slot, the default as a diamond.
pub(super) fn pca_svg(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let points = &data.pca_points;
    let assignment = &data.clustering.assignment;
    if points.len() != data.samples.len() || assignment.len() != data.samples.len() {
        return Err(inconsistent(
            path,
            format!(
                "{} PCA points and {} assignments for {} samples",
                points.len(),
                assignment.len(),
                data.samples.len()
            ),
        ));
    }
    let finite: Vec<&[f64; 2]> = points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()).collect();
    let bound = |axis: usize, pick: fn(f64, f64) -> f64, start: f64| finite.iter().fold(start, |m, p| pick(m, p[axis]));
    let (min_x, max_x) = (bound(0, f64::min, f64::INFINITY), bound(0, f64::max, f64::NEG_INFINITY));
    let (min_y, max_y) = (bound(1, f64::min, f64::INFINITY), bound(1, f64::max, f64::NEG_INFINITY));
    // One scale for both axes keeps the plane's distances, which are the clustering distances.
    let span = if finite.is_empty() { 1.0 } else { (max_x - min_x).max(max_y - min_y) };
    let span = if span > 0.0 { span * 1.1 } else { 1.0 };
    let (mid_x, mid_y) = if finite.is_empty() { (0.0, 0.0) } else { ((min_x + max_x) / 2.0, (min_y + max_y) / 2.0) };
    let scale = PCA_SIDE / span;
    let px = |x: f64| PCA_X0 + PCA_SIDE / 2.0 + (x - mid_x) * scale;
    let py = |y: f64| PCA_Y0 + PCA_SIDE / 2.0 - (y - mid_y) * scale;

    let mut out = String::new();
    svg_open(&mut out, PCA_W, PCA_H, "Samples in the PCA plane");
    let (left, top, right, bottom) = (PCA_X0, PCA_Y0, PCA_X0 + PCA_SIDE, PCA_Y0 + PCA_SIDE);
    let _ = writeln!(
        out,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{PCA_SIDE}\" height=\"{PCA_SIDE}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for i in 0..=4 {
        let f = f64::from(i) / 4.0;
        let (x, y) = (left + f * PCA_SIDE, bottom - f * PCA_SIDE);
        let (vx, vy) = (mid_x + (f - 0.5) * span, mid_y + (f - 0.5) * span);
        let _ = writeln!(
            out,
            "<line x1=\"{x:.1}\" y1=\"{bottom}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{vx:.3}</text>\n\
             <line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#444\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{vy:.3}</text>",
            bottom + 5.0,
            bottom + 18.0,
            left - 5.0,
            left - 7.0,
            y + 4.0
        );
    }
    if (min_x..=max_x).contains(&0.0) && (min_y..=max_y).contains(&0.0) {
        let _ = writeln!(
            out,
            "<g stroke=\"#ccc\" stroke-dasharray=\"4 4\"><line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{right}\" y2=\"{y:.1}\"/>\
             <line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\"/></g>",
            x = px(0.0),
            y = py(0.0)
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"14\">PC 1</text>\n\
         <text transform=\"translate({:.1} {:.1}) rotate(-90)\" text-anchor=\"middle\" font-size=\"14\">PC 2</text>",
        left + PCA_SIDE / 2.0,
        bottom + 38.0,
        left - 52.0,
        top + PCA_SIDE / 2.0
    );

    let slot_of = |sample: usize| data.order.iter().position(|&s| s == sample);
    let drawable = |i: usize| points[i][0].is_finite() && points[i][1].is_finite();
    let _ = writeln!(out, "<g fill-opacity=\"0.75\">");
    for i in (0..points.len()).filter(|&i| drawable(i) && i != 0 && slot_of(i).is_none()) {
        let _ = writeln!(
            out,
            "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"3\" fill=\"{}\"><title>sample {i}, cluster {}</title></circle>",
            px(points[i][0]),
            py(points[i][1]),
            hex(cluster_colour(assignment[i])),
            assignment[i]
        );
    }
    let _ = writeln!(out, "</g>");
    for (slot, &sample) in data.order.iter().enumerate() {
        if sample >= points.len() || !drawable(sample) {
            return Err(inconsistent(path, format!("ring slot {slot} shows sample {sample}, which has no PCA point")));
        }
        let (x, y) = (px(points[sample][0]), py(points[sample][1]));
        let _ = writeln!(
            out,
            "<circle cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"7\" fill=\"{}\" stroke=\"#222\" stroke-width=\"1.5\">\
             <title>representative, ring slot {}: sample {sample}, cluster {}</title></circle>\
             <text x=\"{:.2}\" y=\"{:.2}\" font-size=\"11\">{}</text>",
            hex(cluster_colour(assignment[sample])),
            slot + 1,
            assignment[sample],
            x + 9.0,
            y - 6.0,
            slot + 1
        );
    }
    if !points.is_empty() && drawable(0) {
        let (x, y) = (px(points[0][0]), py(points[0][1]));
        let _ = writeln!(
            out,
            "<path d=\"M {x:.2} {:.2} L {:.2} {y:.2} L {x:.2} {:.2} L {:.2} {y:.2} Z\" fill=\"{}\" stroke=\"#000\" \
             stroke-width=\"2.5\"><title>default model: sample 0, cluster {}</title></path>",
            y - 10.0,
            x + 10.0,
            y + 10.0,
            x - 10.0,
            hex(cluster_colour(assignment[0])),
            assignment[0]
        );
    }

    let legend_x = right + 30.0;
    let _ = writeln!(
        out,
        "<g font-size=\"12\">\
         <path d=\"M {lx:.1} {:.1} l 7 7 l -7 7 l -7 -7 Z\" fill=\"#fff\" stroke=\"#000\" stroke-width=\"2\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\">default</text>\
         <circle cx=\"{lx:.1}\" cy=\"{:.1}\" r=\"6\" fill=\"#fff\" stroke=\"#222\" stroke-width=\"1.5\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\">representative (ring slot)</text>",
        top,
        legend_x + 14.0,
        top + 11.0,
        top + 30.0,
        legend_x + 14.0,
        top + 34.0,
        lx = legend_x
    );
    for (cluster, size) in data.clustering.sizes.iter().enumerate() {
        let y = top + 58.0 + cluster as f64 * 18.0;
        let _ = writeln!(
            out,
            "<circle cx=\"{legend_x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"{}\"/><text x=\"{:.1}\" y=\"{:.1}\">cluster {cluster}: {size}</text>",
            hex(cluster_colour(cluster)),
            legend_x + 14.0,
            y + 4.0
        );
    }
    let _ = writeln!(out, "</g>\n</svg>");
    Ok(out)
}

pub(super) const BV_X0: f64 = 60.0;
pub(super) const BV_Y0: f64 = 40.0;
pub(super) const BV_PLOT_W: f64 = 680.0;
pub(super) const BV_PLOT_H: f64 = 320.0;
pub(super) const BV_THUMB: f64 = 240.0;
pub(super) const BV_W: u32 = 1180;
pub(super) const BV_H: u32 = 440;

/// One line colour per attribute, none of them black (the score's): the palette's first seven
/// and its cyan (its grey would be hard to tell from the score line).
pub(super) const ATTRIBUTE_COLOURS: [[u8; 3]; 8] = [
    CLUSTER_COLOURS[0],
    CLUSTER_COLOURS[1],
    CLUSTER_COLOURS[2],
    CLUSTER_COLOURS[3],
    CLUSTER_COLOURS[4],
    CLUSTER_COLOURS[5],
    CLUSTER_COLOURS[6],
    CLUSTER_COLOURS[9],
];

/// Fig. 3: the normalised attributes (thin) and the score (thick) per viewpoint, the best one
/// marked, and the default model's thumbnail from that view.
pub(super) fn bestview_svg(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let views = &data.best_view.views;
    let best = data.best_view.index;
    if best >= views.len() {
        return Err(inconsistent(path, format!("best view {best} of {} viewpoints", views.len())));
    }
    let thumbnail = &data.thumbnails.center.image;
    let png = encode_png(thumbnail.as_raw(), thumbnail.width(), thumbnail.height(), ExtendedColorType::Rgba8, path)?;

    // Band centres, so that a single viewpoint still sits inside the plot.
    let x = |i: usize| BV_X0 + BV_PLOT_W * (i as f64 + 0.5) / views.len() as f64;
    let y = |v: f64| BV_Y0 + BV_PLOT_H * (1.0 - v.clamp(0.0, 1.0));
    let (left, top, right, bottom) = (BV_X0, BV_Y0, BV_X0 + BV_PLOT_W, BV_Y0 + BV_PLOT_H);

    let mut out = String::new();
    svg_open(&mut out, BV_W, BV_H, "Best view: normalised attributes and score per viewpoint");
    let _ = writeln!(
        out,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{BV_PLOT_W}\" height=\"{BV_PLOT_H}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for i in 0..=4 {
        let v = f64::from(i) / 4.0;
        let _ = writeln!(
            out,
            "<line x1=\"{left}\" y1=\"{yy:.1}\" x2=\"{right}\" y2=\"{yy:.1}\" stroke=\"#eee\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{v:.2}</text>",
            left - 6.0,
            y(v) + 4.0,
            yy = y(v)
        );
    }

    // Viewpoints run azimuth-fastest within each elevation ring: separate and label the rings.
    let mut ring_start = 0;
    for i in 1..=views.len() {
        if i < views.len() && views[i].viewpoint.elevation == views[ring_start].viewpoint.elevation {
            continue;
        }
        let ring_left = BV_X0 + BV_PLOT_W * ring_start as f64 / views.len() as f64;
        let ring_right = BV_X0 + BV_PLOT_W * i as f64 / views.len() as f64;
        if ring_start > 0 {
            let _ = writeln!(
                out,
                "<line x1=\"{ring_left:.1}\" y1=\"{top}\" x2=\"{ring_left:.1}\" y2=\"{bottom}\" stroke=\"#999\"/>"
            );
        }
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#555\">elevation {}°</text>",
            (ring_left + ring_right) / 2.0,
            top - 8.0,
            views[ring_start].viewpoint.elevation
        );
        ring_start = i;
    }
    let label_every = views.len().div_ceil(16).max(1);
    for (i, view) in views.iter().enumerate().filter(|(i, _)| i % label_every == 0) {
        let _ = writeln!(
            out,
            "<line x1=\"{xx:.1}\" y1=\"{bottom}\" x2=\"{xx:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\
             <text x=\"{xx:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"10\">{}°</text>",
            bottom + 4.0,
            bottom + 16.0,
            view.viewpoint.azimuth,
            xx = x(i)
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">viewpoint (azimuth)</text>\n\
         <text transform=\"translate({:.1} {:.1}) rotate(-90)\" text-anchor=\"middle\">normalised attribute, score</text>",
        left + BV_PLOT_W / 2.0,
        bottom + 36.0,
        left - 40.0,
        top + BV_PLOT_H / 2.0
    );

    let polyline = |value: &dyn Fn(usize) -> f64| -> String {
        (0..views.len()).map(|i| format!("{:.2},{:.2}", x(i), y(value(i)))).collect::<Vec<_>>().join(" ")
    };
    for (j, colour) in ATTRIBUTE_COLOURS.iter().enumerate() {
        let _ = writeln!(
            out,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.2\" stroke-opacity=\"0.85\"/>",
            polyline(&|i| f64::from(views[i].normalized[j])),
            hex(*colour)
        );
    }
    let _ = writeln!(
        out,
        "<polyline points=\"{}\" fill=\"none\" stroke=\"#000\" stroke-width=\"3\"/>",
        polyline(&|i| f64::from(views[i].score))
    );

    let chosen = &views[best];
    let bx = x(best);
    let _ = writeln!(
        out,
        "<line x1=\"{bx:.2}\" y1=\"{top}\" x2=\"{bx:.2}\" y2=\"{bottom}\" stroke=\"#e4002b\" stroke-width=\"2\" stroke-dasharray=\"6 3\"/>\
         <circle cx=\"{bx:.2}\" cy=\"{:.2}\" r=\"5\" fill=\"#e4002b\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" fill=\"#e4002b\" text-anchor=\"{}\">best: view {best}, azimuth {}°, elevation {}°, score {:.3}</text>",
        y(f64::from(chosen.score)),
        if bx < left + BV_PLOT_W / 2.0 { bx + 6.0 } else { bx - 6.0 },
        top + 14.0,
        if bx < left + BV_PLOT_W / 2.0 { "start" } else { "end" },
        chosen.viewpoint.azimuth,
        chosen.viewpoint.elevation,
        chosen.score
    );

    let legend_x = right + 20.0;
    for (j, name) in ATTRIBUTE_NAMES.iter().enumerate() {
        let ly = top + 10.0 + j as f64 * 20.0;
        let _ = writeln!(
            out,
            "<line x1=\"{legend_x:.1}\" y1=\"{ly:.1}\" x2=\"{:.1}\" y2=\"{ly:.1}\" stroke=\"{}\" stroke-width=\"2\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\">a{} {}</text>",
            legend_x + 22.0,
            hex(ATTRIBUTE_COLOURS[j]),
            legend_x + 28.0,
            ly + 4.0,
            j + 1,
            escape(name)
        );
    }
    let ly = top + 10.0 + ATTRIBUTE_NAMES.len() as f64 * 20.0;
    let _ = writeln!(
        out,
        "<line x1=\"{legend_x:.1}\" y1=\"{ly:.1}\" x2=\"{:.1}\" y2=\"{ly:.1}\" stroke=\"#000\" stroke-width=\"3\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" font-weight=\"bold\">score</text>",
        legend_x + 22.0,
        legend_x + 28.0,
        ly + 4.0
    );

    let thumb_x = f64::from(BV_W) - BV_THUMB - 20.0;
    let _ = writeln!(
        out,
        "<rect x=\"{thumb_x:.1}\" y=\"{top}\" width=\"{BV_THUMB}\" height=\"{BV_THUMB}\" fill=\"none\" stroke=\"#ccc\"/>\
         <image x=\"{thumb_x:.1}\" y=\"{top}\" width=\"{BV_THUMB}\" height=\"{BV_THUMB}\" href=\"data:image/png;base64,{}\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">best view (view {best})</text>\n</svg>",
        base64::engine::general_purpose::STANDARD.encode(&png),
        thumb_x + BV_THUMB / 2.0,
        top + BV_THUMB + 18.0
    );
    Ok(out)
}

// ------------------------------------------------------------------------------------------
// Tables

pub(super) const INFLUENCE_CELL: f64 = 44.0;
pub(super) const INFLUENCE_LABELS: f64 = 150.0;

/// Parameters × (all, a1..a8) as a grid of cells shaded by the index, the value written in each
/// (the report's plot, which the explorer serves too).
pub fn influence_svg(influence: &[Influence]) -> String {
    let columns = DIMENSIONS + 1;
    let width = (INFLUENCE_LABELS + INFLUENCE_CELL * columns as f64 + 10.0) as u32;
    let height = (30.0 + INFLUENCE_CELL * influence.len() as f64 + 10.0) as u32;
    let mut out = String::new();
    svg_open(&mut out, width, height, "first-order sensitivity of each attribute to each parameter");
    let heads = std::iter::once("all").chain(ATTRIBUTE_NAMES.iter().copied());
    for (c, name) in heads.enumerate() {
        let x = INFLUENCE_LABELS + INFLUENCE_CELL * (c as f64 + 0.5);
        let _ = writeln!(out, "<text x=\"{x:.1}\" y=\"20\" text-anchor=\"middle\">{}</text>", escape(name));
    }
    for (r, entry) in influence.iter().enumerate() {
        let y = 30.0 + INFLUENCE_CELL * r as f64;
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            INFLUENCE_LABELS - 8.0,
            y + INFLUENCE_CELL * 0.5 + 4.0,
            escape(&entry.param)
        );
        for (c, value) in std::iter::once(entry.total).chain(entry.attributes).enumerate() {
            let x = INFLUENCE_LABELS + INFLUENCE_CELL * c as f64;
            // White at 0 to dark blue at 1; the text turns white where the cell is dark.
            let shade = |full: f64| (255.0 - (255.0 - full) * value.clamp(0.0, 1.0)).round() as u8;
            let fill = hex([shade(31.0), shade(78.0), shade(140.0)]);
            let ink = if value > 0.55 { "#ffffff" } else { "#222222" };
            let _ = writeln!(
                out,
                "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{w:.1}\" fill=\"{fill}\" stroke=\"#dddddd\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"{ink}\">{value:.2}</text>",
                x + INFLUENCE_CELL * 0.5,
                y + INFLUENCE_CELL * 0.5 + 4.0,
                w = INFLUENCE_CELL
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

// ------------------------------------------------------------------------------------------
// The page
