//! The `omnidrive.*` ONNX metadata written by `python -m omnidrive.export`
//! (`host/python/omnidrive/export/preprocess.py`, `InputSpec.to_metadata`) → the blob's
//! preprocessing. The firmware converts camera frames exactly as this says, so a missing or
//! unknown key is an error rather than a guess (command-line overrides can fill gaps).

use std::collections::HashMap;

use omnidrive_runtime::format::{ChannelOrder, Crop, Normalisation};

use crate::error::{CompileError, Result};

/// What the blob records about preprocessing and outputs, before it meets the graph.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelMeta {
    /// Pixel mapping.
    pub normalisation: Normalisation,
    /// Channel order of the input tensor.
    pub channel_order: ChannelOrder,
    /// A plain `N×C×H×W` input is robotics-rl-srl's transposed `N×C×W×H`.
    pub rlsrl_layout: bool,
    /// One name per output.
    pub actions: Vec<String>,
    /// Crop before resize.
    pub crop: Crop,
    /// Image size recorded by the exporter (checked against the graph), `(height, width)`.
    pub image_size: Option<(u32, u32)>,
}

/// Command-line overrides (each replaces the metadata value).
#[derive(Debug, Clone, Default)]
pub struct MetaOverrides {
    /// `raw255`, `unit`, `imagenet` or `perframe`.
    pub normalisation: Option<Normalisation>,
    /// Action names.
    pub actions: Option<Vec<String>>,
    /// Crop mode.
    pub crop: Option<Crop>,
    /// Force the robotics-rl-srl layout for a plain NCHW input.
    pub rlsrl_layout: Option<bool>,
}

/// Parses a normalisation name as the CLI and the metadata use it.
pub fn parse_normalisation(s: &str) -> Option<Normalisation> {
    match s {
        "raw255" => Some(Normalisation::Raw255),
        "unit" => Some(Normalisation::Unit),
        "imagenet" => Some(Normalisation::IMAGENET),
        "perframe" => Some(Normalisation::PER_FRAME),
        _ => None,
    }
}

fn floats3(md: &HashMap<String, String>, key: &str) -> Result<[f32; 3]> {
    let s = md.get(key).ok_or_else(|| CompileError::Metadata(format!("metadata lacks {key}")))?;
    let v: Vec<f32> = serde_json::from_str(s).map_err(|e| CompileError::Metadata(format!("{key} = {s:?} is not a JSON list of numbers: {e}")))?;
    v.try_into().map_err(|_| CompileError::Metadata(format!("{key} must have 3 values")))
}

/// Reads the metadata; keys missing from the file must come from `ov`.
pub fn read(md: &HashMap<String, String>, ov: &MetaOverrides) -> Result<ModelMeta> {
    let has_omnidrive = md.keys().any(|k| k.starts_with("omnidrive."));
    let missing = |what: &str, flag: &str| {
        CompileError::Metadata(format!(
            "the ONNX file does not say its {what}{}; export it with `python -m omnidrive.export` or pass {flag}",
            if has_omnidrive { "" } else { " (it has no omnidrive.* metadata)" }
        ))
    };
    let normalisation = match (&ov.normalisation, md.get("omnidrive.normalisation")) {
        (Some(n), _) => *n,
        (None, Some(name)) => match parse_normalisation(name) {
            Some(Normalisation::PerFrame { .. }) => match md.get("omnidrive.perframe_eps_u8") {
                None => Normalisation::PER_FRAME,
                Some(s) => match s.trim().parse::<f32>() {
                    Ok(eps) if eps.is_finite() && eps > 0.0 => Normalisation::PerFrame { eps },
                    _ => {
                        return Err(CompileError::Metadata(format!(
                            "omnidrive.perframe_eps_u8 = {s:?} must be a positive number of grey levels (the exporter writes 1.0)"
                        )));
                    }
                },
            },
            Some(n) => n,
            None => {
                // Any other mode is stored as per-channel mean/std in uint8 units.
                let (m, s) = (floats3(md, "omnidrive.input_mean_u8")?, floats3(md, "omnidrive.input_std_u8")?);
                Normalisation::MeanStd { mean: m.map(|v| v / 255.0), std: s.map(|v| v / 255.0) }
            }
        },
        (None, None) => return Err(missing("input normalisation", "--input-norm raw255|unit|imagenet|perframe")),
    };
    let channel_order = match md.get("omnidrive.channel_order").map(String::as_str) {
        None | Some("RGB") => ChannelOrder::Rgb,
        Some("BGR") => ChannelOrder::Bgr,
        Some(o) => return Err(CompileError::Metadata(format!("omnidrive.channel_order = {o:?}: expected RGB or BGR"))),
    };
    let rlsrl_layout = match (ov.rlsrl_layout, md.get("omnidrive.layout").map(String::as_str)) {
        (Some(b), _) => b,
        (None, Some("rlsrl")) => true,
        (None, Some("nchw") | None) => false,
        (None, Some(o)) => return Err(CompileError::Metadata(format!("omnidrive.layout = {o:?}: expected rlsrl or nchw"))),
    };
    let actions = match (&ov.actions, md.get("omnidrive.action_names")) {
        (Some(a), _) => a.clone(),
        (None, Some(s)) => serde_json::from_str(s)
            .map_err(|e| CompileError::Metadata(format!("omnidrive.action_names = {s:?} is not a JSON list of strings: {e}")))?,
        (None, None) => return Err(missing("action names", "--actions a,b,c,d")),
    };
    let crop = match (ov.crop, md.get("omnidrive.crop").map(String::as_str)) {
        (Some(c), _) => c,
        (None, None | Some("none")) => Crop::None,
        (None, Some("centre_square")) => Crop::CentreSquare,
        (None, Some(o)) => return Err(CompileError::Metadata(format!("omnidrive.crop = {o:?}: expected none or centre_square"))),
    };
    let dim = |k: &str| md.get(k).and_then(|v| v.parse::<u32>().ok());
    let image_size = dim("omnidrive.input_height").zip(dim("omnidrive.input_width"));
    Ok(ModelMeta { normalisation, channel_order, rlsrl_layout, actions, crop, image_size })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn md(pairs: &[(&str, &str)]) -> HashMap<String, String> {
        let mut m: HashMap<String, String> = [("omnidrive.action_names", r#"["+x","-x","+y","-y"]"#)]
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        m.extend(pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())));
        m
    }

    #[test]
    fn perframe_reads_its_eps_and_refuses_a_bad_one() {
        let ov = MetaOverrides::default();
        let n = |pairs: &[(&str, &str)]| read(&md(pairs), &ov).map(|m| m.normalisation);
        assert_eq!(n(&[("omnidrive.normalisation", "perframe")]).unwrap(), Normalisation::PER_FRAME);
        assert_eq!(
            n(&[("omnidrive.normalisation", "perframe"), ("omnidrive.perframe_eps_u8", "2.5")]).unwrap(),
            Normalisation::PerFrame { eps: 2.5 }
        );
        for bad in ["0", "-1", "nan", "x"] {
            let e = n(&[("omnidrive.normalisation", "perframe"), ("omnidrive.perframe_eps_u8", bad)]).unwrap_err();
            assert!(e.to_string().contains("perframe_eps_u8"), "{bad}: {e}");
        }
        assert_eq!(n(&[("omnidrive.normalisation", "imagenet")]).unwrap(), Normalisation::IMAGENET);
        assert_eq!(parse_normalisation("perframe"), Some(Normalisation::PER_FRAME));
    }
}
