//! models/: the default model and the ring representatives as `.glb`, their parameters and
//! start shape in the scene's extras.

use super::*;

/// A shown model as `.glb`, its parameters and start shape in the scene's extras.
pub(super) fn model_glb(data: &GalleryData, index: usize, model: &Model, path: &Path) -> Result<Vec<u8>, ReportError> {
    let sample = data
        .samples
        .get(index)
        .ok_or_else(|| inconsistent(path, format!("model of sample {index} of {}", data.samples.len())))?;
    let params: serde_json::Map<String, serde_json::Value> =
        data.param_names.iter().cloned().zip(sample.params.iter().map(|v| serde_json::json!(v))).collect();
    let extras = serde_json::json!({"params": params, "start_shape": sample.start_shape, "sample": index});
    encode_glb(model, &extras, path).map_err(|e| inconsistent(path, e.to_string()))
}
