//! TUM RGB-D `rgb.txt` / `depth.txt` lists (`timestamp filename` per line) and the
//! benchmark's timestamp association (associate.py).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::io::text_table;
use crate::model::{Location, Problem};

/// One image of a TUM list.
#[derive(Debug, Clone, PartialEq)]
pub struct ListedImage {
    /// Seconds.
    pub timestamp_s: f64,
    /// Path relative to the sequence folder, as written in the list.
    pub relative_path: PathBuf,
    /// Line in the list file.
    pub line: usize,
}

/// Reads a list file; malformed lines are reported and left out.
pub fn read_image_list(
    path: &Path,
) -> Result<(Vec<ListedImage>, Vec<Problem>), crate::io::FileError> {
    let text = crate::io::read_text(path)?;
    Ok(parse_image_list(path, &text))
}

/// Parses list text; see [`read_image_list`].
#[must_use]
pub fn parse_image_list(path: &Path, text: &str) -> (Vec<ListedImage>, Vec<Problem>) {
    let mut images = Vec::new();
    let mut problems = Vec::new();
    for row in text_table::rows(text) {
        let timestamp = row.fields[0].parse::<f64>().ok().filter(|t| t.is_finite());
        match (timestamp, row.fields.get(1)) {
            (Some(timestamp_s), Some(name)) => images.push(ListedImage {
                timestamp_s,
                relative_path: PathBuf::from(name),
                line: row.line,
            }),
            _ => problems.push(Problem::error(
                Some(path.to_owned()),
                Some(Location::Line(row.line)),
                format!(
                    "expected `timestamp filename`, found {:?}; line skipped",
                    row.fields.join(" ")
                ),
            )),
        }
    }
    (images, problems)
}

/// Formats a list file with a comment header.
#[must_use]
pub fn format_image_list(header: &str, images: &[(f64, &str)]) -> String {
    let mut text = format!("# {header}\n# timestamp filename\n");
    for (timestamp_s, name) in images {
        let _ = writeln!(text, "{timestamp_s:.6} {name}");
    }
    text
}

/// Associates two timestamp lists as associate.py does: every pair with
/// `|a − (b + offset_s)| < max_difference_s` is a candidate, candidates are taken greedily
/// from the smallest difference, each entry used once. Returns index pairs sorted by `a`.
#[must_use]
pub fn associate(
    a_s: &[f64],
    b_s: &[f64],
    offset_s: f64,
    max_difference_s: f64,
) -> Vec<(usize, usize)> {
    let mut b_order: Vec<usize> = (0..b_s.len()).collect();
    b_order.sort_by(|&i, &j| b_s[i].total_cmp(&b_s[j]));
    let shifted: Vec<f64> = b_order.iter().map(|&j| b_s[j] + offset_s).collect();
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &a) in a_s.iter().enumerate() {
        let start = shifted.partition_point(|&b| b <= a - max_difference_s);
        for (k, &b) in shifted.iter().enumerate().skip(start) {
            let difference = (a - b).abs();
            if b >= a + max_difference_s {
                break;
            }
            if difference < max_difference_s {
                candidates.push((difference, i, b_order[k]));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut a_used = vec![false; a_s.len()];
    let mut b_used = vec![false; b_s.len()];
    let mut matches = Vec::new();
    for (_, i, j) in candidates {
        if !a_used[i] && !b_used[j] {
            a_used[i] = true;
            b_used[j] = true;
            matches.push((i, j));
        }
    }
    matches.sort_unstable();
    matches
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_one_to_one_within_tolerance() {
        // b[1] is nearest to both a[0] and a[1]; the closer pair wins, a[0] takes b[0].
        let a = [1.000, 1.030, 2.0];
        let b = [0.985, 1.025, 5.0];
        assert_eq!(associate(&a, &b, 0.0, 0.02), vec![(0, 0), (1, 1)]);
        // With a large tolerance the greedy order matters: (1,1) diff 0.005 first.
        assert_eq!(associate(&a, &b, 0.0, 0.1), vec![(0, 0), (1, 1)]);
        // The offset shifts b.
        assert_eq!(associate(&[1.0], &[0.5], 0.5, 0.02), vec![(0, 0)]);
    }

    #[test]
    fn malformed_lines_are_reported_with_their_line() {
        let (images, problems) = parse_image_list(
            Path::new("rgb.txt"),
            "# c\n1.0 rgb/1.png\nx rgb/2.png\n3.0\n",
        );
        assert_eq!(images.len(), 1);
        assert_eq!(problems.len(), 2);
        assert_eq!(problems[0].location, Some(Location::Line(3)));
    }
}
