//! samples.csv: every sample's parameters, cluster and attribute vector, with fields that a
//! spreadsheet would run as formulas made text.

use super::*;

/// A CSV field, quoted when it holds a separator, a quote or a line break (RFC 4180). A field
/// that a spreadsheet would run as a formula (it starts with `=`, `+`, `-`, `@`, a tab or a
/// carriage return and is not a number) gets a leading `'`, which makes it text.
pub(super) fn csv_field(text: &str) -> Cow<'_, str> {
    let formula = text.starts_with(['=', '+', '-', '@', '\t', '\r']) && text.parse::<f64>().is_err();
    let text = if formula { Cow::Owned(format!("'{text}")) } else { Cow::Borrowed(text) };
    if text.contains([',', '"', '\n', '\r']) {
        Cow::Owned(format!("\"{}\"", text.replace('"', "\"\"")))
    } else {
        text
    }
}

/// One row per sample: index, start shape, parameters, cluster, a1..a8 (cluster variant), then
/// d1..dk where the run computed shape descriptors.
/// Floats use `Display`, the shortest text that reads back to the same f32.
/// Every sample with its cluster, after checking that the record agrees with itself.
pub(super) fn samples_with_clusters<'a>(
    data: &'a GalleryData,
    path: &Path,
) -> Result<impl Iterator<Item = (&'a SampleRecord, usize)>, ReportError> {
    let assignment = &data.clustering.assignment;
    if assignment.len() != data.samples.len() {
        return Err(inconsistent(path, format!("{} assignments for {} samples", assignment.len(), data.samples.len())));
    }
    if let Some(sample) = data.samples.iter().find(|s| s.params.len() != data.param_names.len()) {
        return Err(inconsistent(
            path,
            format!(
                "sample {} has {} parameter values for {} names",
                sample.index,
                sample.params.len(),
                data.param_names.len()
            ),
        ));
    }
    let k = data.descriptors.floats();
    if let Some(sample) = data.samples.iter().find(|s| s.descriptors.len() != k) {
        return Err(inconsistent(
            path,
            format!("sample {} has {} descriptor floats for {k}", sample.index, sample.descriptors.len()),
        ));
    }
    Ok(data.samples.iter().zip(assignment.iter().copied()))
}

pub(super) fn samples_csv(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let rows = samples_with_clusters(data, path)?;
    let mut out = String::from("index,start_shape");
    for name in &data.param_names {
        out.push(',');
        out.push_str(&csv_field(name));
    }
    out.push_str(",cluster");
    for j in 1..=ATTRIBUTE_NAMES.len() {
        let _ = write!(out, ",a{j}");
    }
    for j in 1..=data.descriptors.floats() {
        let _ = write!(out, ",d{j}");
    }
    out.push('\n');
    for (sample, cluster) in rows {
        let _ = write!(out, "{},{}", sample.index, csv_field(&sample.start_shape));
        for value in &sample.params {
            out.push(',');
            out.push_str(&csv_field(value));
        }
        let _ = write!(out, ",{cluster}");
        for a in sample.vector.0.iter().chain(&sample.descriptors) {
            let _ = write!(out, ",{a}");
        }
        out.push('\n');
    }
    Ok(out)
}
