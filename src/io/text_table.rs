//! Whitespace/comma/tab separated text tables with `#` comments, as the TUM RGB-D
//! benchmark's scripts read them.

/// One non-empty line of a text table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row<'a> {
    /// 1-based line number in the file.
    pub line: usize,
    /// The fields, in order.
    pub fields: Vec<&'a str>,
}

/// Splits `text` into rows: `#` starts a comment, fields are separated by any run of
/// spaces, tabs or commas, and empty lines are skipped.
#[must_use]
pub fn rows(text: &str) -> Vec<Row<'_>> {
    text.lines()
        .enumerate()
        .filter_map(|(index, line)| {
            let content = line.split('#').next().unwrap_or("");
            let fields: Vec<&str> = content
                .split([' ', '\t', ',', '\r'])
                .filter(|f| !f.is_empty())
                .collect();
            (!fields.is_empty()).then_some(Row {
                line: index + 1,
                fields,
            })
        })
        .collect()
}

/// A field of a row that is not a number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("field {column} ({field:?}) is not a number")]
pub struct NotANumber {
    /// The field's place in the row, from 1.
    pub column: usize,
    /// The field as written.
    pub field: String,
}

/// Parses every field of a row as a float, or says which field is not a number.
pub fn parse_floats(row: &Row<'_>) -> Result<Vec<f64>, NotANumber> {
    row.fields
        .iter()
        .enumerate()
        .map(|(column, field)| {
            field.parse::<f64>().map_err(|_| NotANumber {
                column: column + 1,
                field: (*field).to_owned(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_commas_tabs_and_blank_lines() {
        let text = "# header\n\n1.0 a.png\n2.0,\tb.png # trailing\n  \n";
        let rows = rows(text);
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].line, 3);
        assert_eq!(rows[1].fields, vec!["2.0", "b.png"]);
    }
}
