//! Files written record by record as frames arrive, so that an export's memory does not
//! grow with the sequence: raw byte files, JSON arrays and JSON objects.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::io::FileError;

/// A file written through a buffer, with its path in every error.
pub struct StreamedFile {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl StreamedFile {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, FileError> {
        let file = std::fs::File::create(path).map_err(|source| FileError {
            path: path.to_owned(),
            source,
        })?;
        Ok(Self {
            path: path.to_owned(),
            out: std::io::BufWriter::new(file),
        })
    }

    /// The file's path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends `bytes`.
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), FileError> {
        self.out.write_all(bytes).map_err(|source| FileError {
            path: self.path.clone(),
            source,
        })
    }

    /// Appends the little-endian bytes of `values`.
    pub fn write_f64(&mut self, values: &[f64]) -> Result<(), FileError> {
        for value in values {
            self.write(&value.to_le_bytes())?;
        }
        Ok(())
    }

    /// Appends the whole content of the file at `source`.
    pub fn append_file(&mut self, source: &Path) -> Result<(), FileError> {
        let mut input = std::fs::File::open(source).map_err(|e| FileError {
            path: source.to_owned(),
            source: e,
        })?;
        std::io::copy(&mut input, &mut self.out).map_err(|source| FileError {
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }

    /// Flushes and closes the file, returning its path.
    pub fn finish(mut self) -> Result<PathBuf, FileError> {
        self.out.flush().map_err(|source| FileError {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.path)
    }
}

/// The elements of a JSON array, compact and comma-separated, without the brackets:
/// spliced into a larger document at the end.
pub struct JsonElements {
    file: StreamedFile,
    count: usize,
}

impl JsonElements {
    /// Creates `path`.
    pub fn create(path: &Path) -> Result<Self, FileError> {
        Ok(Self {
            file: StreamedFile::create(path)?,
            count: 0,
        })
    }

    /// Appends one element.
    pub fn push(&mut self, value: &impl Serialize) -> Result<(), FileError> {
        let text = serde_json::to_vec(value).map_err(|e| FileError {
            path: self.file.path().to_owned(),
            source: std::io::Error::other(e),
        })?;
        if self.count > 0 {
            self.file.write(b",")?;
        }
        self.count += 1;
        self.file.write(&text)
    }

    /// Flushes and closes the file, returning its path.
    pub fn finish(self) -> Result<PathBuf, FileError> {
        self.file.finish()
    }
}

/// A JSON object written one `"key": value` line at a time (values already serialised),
/// closed by [`JsonObjectFile::finish`].
pub struct JsonObjectFile {
    file: StreamedFile,
    count: usize,
}

impl JsonObjectFile {
    /// Creates `path` and opens the object.
    pub fn create(path: &Path) -> Result<Self, FileError> {
        let mut file = StreamedFile::create(path)?;
        file.write(b"{\n")?;
        Ok(Self { file, count: 0 })
    }

    /// Appends `"key": value`; `value` must be JSON.
    pub fn push(&mut self, key: &str, value: &str) -> Result<(), FileError> {
        if self.count > 0 {
            self.file.write(b",\n")?;
        }
        self.count += 1;
        self.file.write(format!("  \"{key}\": {value}").as_bytes())
    }

    /// Closes the object and the file.
    pub fn finish(mut self) -> Result<(), FileError> {
        self.file.write(b"\n}\n")?;
        self.file.finish().map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elements_spliced_into_brackets_equal_the_serialised_array() {
        let dir = tempfile::tempdir().unwrap();
        for values in [
            vec![],
            vec![serde_json::json!({"a": 1})],
            vec![
                serde_json::json!({"a": [1.5, "x"]}),
                serde_json::json!(null),
                serde_json::json!("é\"\n"),
            ],
        ] {
            let path = dir.path().join("elements");
            let mut elements = JsonElements::create(&path).unwrap();
            for value in &values {
                elements.push(value).unwrap();
            }
            let path = elements.finish().unwrap();
            let spliced = format!("[{}]", std::fs::read_to_string(&path).unwrap());
            assert_eq!(spliced, serde_json::to_string(&values).unwrap());
        }
    }

    #[test]
    fn an_object_file_is_json_with_one_entry_per_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("object.json");
        let object = JsonObjectFile::create(&path).unwrap();
        object.finish().unwrap();
        let empty: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(empty, serde_json::json!({}));

        let mut object = JsonObjectFile::create(&path).unwrap();
        object.push("0", "{\"x\":1}").unwrap();
        object.push("7", "[2,3]").unwrap();
        object.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, "{\n  \"0\": {\"x\":1},\n  \"7\": [2,3]\n}\n");
    }
}
