//! What a keypoint detector was trained on, as far as reading its predictions needs: the
//! class name of each class id, the keypoint slots per object and the image files. Read
//! from the dataset the detector was trained on: an Ultralytics `dataset.yaml` (`names`,
//! `kpt_shape`) or a COCO file (`categories`, `images`).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::pose::detections::DetectionsError;

/// A detector's dataset description.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DetectorDataset {
    /// The file it was read from.
    pub path: PathBuf,
    /// Class name by class id (YOLO's 0-based class, COCO's `category_id`).
    pub class_names: BTreeMap<u64, String>,
    /// YOLO's `kpt_shape`: keypoint slots per object and values per slot (2 or 3).
    pub keypoint_shape: Option<(usize, usize)>,
    /// Image file name by COCO image id.
    pub image_names: HashMap<u64, String>,
}

/// Reads a `dataset.yaml` (by its extension `.yaml`/`.yml`) or a COCO JSON file.
pub fn read_detector_dataset(path: &Path) -> Result<DetectorDataset, DetectionsError> {
    let text = crate::io::read_text(path)?;
    let yaml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"));
    if yaml {
        read_yaml(path, &text)
    } else {
        read_coco(path, &text)
    }
}

fn invalid(path: &Path, message: String) -> DetectionsError {
    DetectionsError::Invalid {
        path: path.to_owned(),
        message,
    }
}

fn read_coco(path: &Path, text: &str) -> Result<DetectorDataset, DetectionsError> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        invalid(
            path,
            format!(
                "line {}, column {}: not JSON (a dataset is a `dataset.yaml` or a COCO file): {e}",
                e.line(),
                e.column()
            ),
        )
    })?;
    let mut dataset = DetectorDataset {
        path: path.to_owned(),
        ..DetectorDataset::default()
    };
    if let Some(categories) = value.get("categories").and_then(|c| c.as_array()) {
        for (i, category) in categories.iter().enumerate() {
            let (Some(id), Some(name)) = (
                category.get("id").and_then(serde_json::Value::as_u64),
                category.get("name").and_then(|n| n.as_str()),
            ) else {
                return Err(invalid(
                    path,
                    format!("category {i} needs an `id` and a `name`"),
                ));
            };
            dataset.class_names.insert(id, name.to_owned());
        }
    }
    if let Some(images) = value.get("images").and_then(|c| c.as_array()) {
        for (i, image) in images.iter().enumerate() {
            let (Some(id), Some(name)) = (
                image.get("id").and_then(serde_json::Value::as_u64),
                image.get("file_name").and_then(|n| n.as_str()),
            ) else {
                return Err(invalid(
                    path,
                    format!("image {i} needs an `id` and a `file_name`"),
                ));
            };
            dataset.image_names.insert(id, name.to_owned());
        }
    }
    if dataset.class_names.is_empty() && dataset.image_names.is_empty() {
        return Err(invalid(
            path,
            "a COCO file without `categories` or `images`".to_owned(),
        ));
    }
    Ok(dataset)
}

/// A YAML scalar without its quotes (double-quoted with `\"`, `\\` and `\uXXXX` escapes,
/// as kpa writes them, or single-quoted).
fn unquote(text: &str) -> String {
    let text = text.trim();
    if let Some(inner) = text.strip_prefix('\'').and_then(|t| t.strip_suffix('\'')) {
        return inner.replace("''", "'");
    }
    let Some(inner) = text.strip_prefix('"').and_then(|t| t.strip_suffix('"')) else {
        return text.to_owned();
    };
    let mut out = String::new();
    let mut chars = inner.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('u') => {
                let code: String = chars.by_ref().take(4).collect();
                if let Some(c) = u32::from_str_radix(&code, 16).ok().and_then(char::from_u32) {
                    out.push(c);
                }
            }
            Some('n') => out.push('\n'),
            Some('t') => out.push('\t'),
            Some(other) => out.push(other),
            None => {}
        }
    }
    out
}

/// Drops a `# comment` that is not inside quotes.
fn without_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    for (i, c) in line.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if i == 0 || line[..i].ends_with(' ') => return &line[..i],
            _ => {}
        }
    }
    line
}

/// Splits a flow sequence or mapping's body at the commas outside quotes.
fn split_flow(body: &str) -> Vec<String> {
    let (mut parts, mut current, mut quote) = (Vec::new(), String::new(), None::<char>);
    for c in body.chars() {
        match (quote, c) {
            (None, '"' | '\'') => {
                quote = Some(c);
                current.push(c);
            }
            (Some(q), c) if c == q => {
                quote = None;
                current.push(c);
            }
            (None, ',') => parts.push(std::mem::take(&mut current)),
            _ => current.push(c),
        }
    }
    if !current.trim().is_empty() {
        parts.push(current);
    }
    parts
}

/// Reads `names` (a block or flow mapping from ids, or a list) and `kpt_shape`.
fn read_yaml(path: &Path, text: &str) -> Result<DetectorDataset, DetectionsError> {
    let mut dataset = DetectorDataset {
        path: path.to_owned(),
        ..DetectorDataset::default()
    };
    let lines: Vec<&str> = text.lines().map(without_comment).collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        i += 1;
        if line.starts_with([' ', '\t']) {
            continue;
        }
        let Some((key, value)) = line.split_once(':') else {
            continue;
        };
        let value = value.trim();
        match key.trim() {
            "kpt_shape" => {
                let numbers: Vec<usize> = value
                    .trim_start_matches('[')
                    .trim_end_matches(']')
                    .split(',')
                    .map(|v| v.trim().parse::<usize>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| {
                        invalid(path, format!("line {i}: kpt_shape {value:?} is not [K, D]"))
                    })?;
                match numbers.as_slice() {
                    [slots, 2 | 3] => dataset.keypoint_shape = Some((*slots, numbers[1])),
                    _ => {
                        return Err(invalid(
                            path,
                            format!("line {i}: kpt_shape {value:?} is not [K, 2] or [K, 3]"),
                        ));
                    }
                }
            }
            "names" if value.starts_with('[') => {
                let body = value.trim_start_matches('[').trim_end_matches(']');
                for (id, name) in split_flow(body).iter().enumerate() {
                    dataset.class_names.insert(id as u64, unquote(name));
                }
            }
            "names" if value.starts_with('{') => {
                let body = value.trim_start_matches('{').trim_end_matches('}');
                for entry in split_flow(body) {
                    let (id, name) = entry.split_once(':').ok_or_else(|| {
                        invalid(
                            path,
                            format!("line {i}: names entry {entry:?} is not id: name"),
                        )
                    })?;
                    let id = id.trim().parse::<u64>().map_err(|_| {
                        invalid(
                            path,
                            format!("line {i}: class id {:?} is not a number", id.trim()),
                        )
                    })?;
                    dataset.class_names.insert(id, unquote(name));
                }
            }
            "names" => {
                let mut next_list_id = 0;
                while i < lines.len()
                    && (lines[i].starts_with([' ', '\t']) || lines[i].trim().is_empty())
                {
                    let entry = lines[i].trim();
                    i += 1;
                    if entry.is_empty() {
                        continue;
                    }
                    if let Some(name) = entry.strip_prefix("- ") {
                        dataset.class_names.insert(next_list_id, unquote(name));
                        next_list_id += 1;
                    } else if let Some((id, name)) = entry.split_once(':') {
                        let id = id.trim().parse::<u64>().map_err(|_| {
                            invalid(
                                path,
                                format!("line {i}: class id {:?} is not a number", id.trim()),
                            )
                        })?;
                        dataset.class_names.insert(id, unquote(name));
                    }
                }
            }
            _ => {}
        }
    }
    if dataset.class_names.is_empty() {
        return Err(invalid(
            path,
            "no `names` (the class of each id)".to_owned(),
        ));
    }
    Ok(dataset)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_in_every_yaml_form_and_kpt_shape_are_read() {
        let path = Path::new("dataset.yaml");
        for text in [
            "path: \"/x\"\nkpt_shape: [12, 3]\nnames:\n  0: \"crate\"\n  1: 'gas can'\n",
            "kpt_shape: [12,3] # comment\nnames: [crate, 'gas can']\n",
            "names: {0: crate, 1: \"gas can\"}\nkpt_shape: [12, 3]\n",
            "names:\n  - crate\n  - gas can\nkpt_shape: [12, 3]\n",
        ] {
            let dataset = read_yaml(path, text).expect(text);
            assert_eq!(
                dataset.class_names.get(&0).map(String::as_str),
                Some("crate"),
                "{text}"
            );
            assert_eq!(
                dataset.class_names.get(&1).map(String::as_str),
                Some("gas can"),
                "{text}"
            );
            assert_eq!(dataset.keypoint_shape, Some((12, 3)), "{text}");
        }
        assert_eq!(unquote(r#""a \"b\" \u00e9""#), "a \"b\" é");
        assert!(read_yaml(path, "kpt_shape: [12, 4]\nnames: [a]\n").is_err());
        assert!(read_yaml(path, "train: x\n").is_err());
    }
}
