//! design-explorer/data.csv: the columns Design Explorer reads (`in:` parameters, `out:`
//! attributes and cluster, `img`), beside one image per sample.

use super::*;

/// `design-explorer/data.csv`: Design Explorer's columns, `in:` per parameter (the start shape
/// included), `out:` per attribute and the cluster, `img` the sample's image beside it.
pub(super) fn design_explorer_csv(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let mut out = String::from("in:start_shape");
    for name in &data.param_names {
        let _ = write!(out, ",{}", csv_field(&format!("in:{name}")));
    }
    for j in 1..=ATTRIBUTE_NAMES.len() {
        let _ = write!(out, ",out:a{j}");
    }
    out.push_str(",out:cluster,img\n");
    for (sample, cluster) in samples_with_clusters(data, path)? {
        out.push_str(&csv_field(&sample.start_shape));
        for value in &sample.params {
            let _ = write!(out, ",{}", csv_field(value));
        }
        for a in sample.vector.0 {
            let _ = write!(out, ",{a}");
        }
        let _ = writeln!(out, ",{cluster},{}", sample_image_name(sample.index));
    }
    Ok(out)
}
