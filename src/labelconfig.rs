//! Label maps from SemanticKITTI's YAML configuration (`semantic-kitti.yaml`): its
//! `learning_map` (raw label -> training class 0-19), composed with the fixed map from the 19
//! training classes to the 12 grid-map classes.

use anyhow::{bail, Context, Result};
use gridcore::LabelMap;
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

/// Parses the `learning_map` of a SemanticKITTI YAML config. `what` names the file in errors.
pub fn parse_learning_map(text: &str, what: &str) -> Result<LabelMap> {
    let docs =
        YamlLoader::load_from_str(text).with_context(|| format!("{what}: not valid YAML"))?;
    let doc = docs
        .first()
        .with_context(|| format!("{what}: empty YAML document"))?;
    let Yaml::Hash(map) = &doc["learning_map"] else {
        bail!("{what}: no 'learning_map' mapping (raw label -> training class)");
    };
    let mut pairs = Vec::with_capacity(map.len());
    for (k, v) in map {
        let (Some(raw), Some(train)) = (k.as_i64(), v.as_i64()) else {
            bail!("{what}: learning_map entry {k:?}: {v:?} is not an integer pair");
        };
        let raw = u16::try_from(raw)
            .ok()
            .filter(|&r| usize::from(r) < gridcore::labels::RAW_LABELS)
            .with_context(|| {
                format!(
                    "{what}: learning_map raw label {raw} is outside 0..{}",
                    gridcore::labels::RAW_LABELS
                )
            })?;
        let train = u8::try_from(train)
            .ok()
            .filter(|&t| t <= 19)
            .with_context(|| {
                format!("{what}: learning_map maps {raw} to {train}, not a training class 0-19")
            })?;
        pairs.push((raw, train));
    }
    LabelMap::from_learning_map(&pairs).with_context(|| format!("{what}: learning_map"))
}

/// Reads a label map from a SemanticKITTI YAML file.
pub fn read_label_map(path: &Path) -> Result<LabelMap> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    parse_learning_map(&text, &path.display().to_string())
}

/// The label map of `config` (a SemanticKITTI YAML file), or the default one.
pub fn label_map(config: Option<&Path>) -> Result<LabelMap> {
    match config {
        Some(p) => read_label_map(p),
        None => Ok(LabelMap::default()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_learning_map_as_yaml_gives_the_default_map() {
        let mut yaml = String::from("name: kitti\nlearning_map:\n");
        for (raw, train) in gridcore::labels::SEMANTICKITTI_LEARNING_MAP {
            yaml.push_str(&format!("  {raw} : {train}     # comment\n"));
        }
        assert_eq!(
            parse_learning_map(&yaml, "k.yaml").unwrap(),
            LabelMap::default()
        );
        let e = parse_learning_map("learning_map:\n  10: 25\n", "k.yaml").unwrap_err();
        assert!(e.to_string().contains("not a training class"), "{e}");
        let e = parse_learning_map("labels:\n  0: x\n", "k.yaml").unwrap_err();
        assert!(e.to_string().contains("no 'learning_map'"), "{e}");
    }
}
