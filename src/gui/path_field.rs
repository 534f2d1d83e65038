//! A typed path with completion, for where a file dialog is missing or slower than typing:
//! while the field is in use, the folders (and for files, the files with the wanted
//! extensions) that complete what is typed are listed under it to click, and Tab extends
//! the text as far as they all agree, as a shell does.

use std::path::Path;

use egui::{Key, Modifiers};

use crate::gui::dialogs::PathKind;

/// Completions listed at most.
const MAX_COMPLETIONS: usize = 8;

/// `typed` with a leading `~` (alone or before `/`) replaced by the home folder, as a shell
/// reads it.
#[must_use]
pub fn expand_home(typed: &str) -> String {
    let home = std::env::var_os("HOME").map(|h| h.to_string_lossy().into_owned());
    match (typed.strip_prefix('~'), home) {
        (Some(rest), Some(home)) if rest.is_empty() || rest.starts_with('/') => home + rest,
        _ => typed.to_owned(),
    }
}

/// The entries that complete `typed` (`~` read as the home folder): those of its folder
/// part whose names start with its last part, folders ending in `/`, sorted; hidden ones
/// only when the last part starts with a dot. Nothing when the folder cannot be read.
#[must_use]
pub fn completions(typed: &str, kind: PathKind) -> Vec<String> {
    let expanded = expand_home(typed);
    let typed = expanded.as_str();
    let (folder, prefix) = match typed.rfind('/') {
        Some(i) => (&typed[..=i], &typed[i + 1..]),
        None => ("", typed),
    };
    let listed = if folder.is_empty() {
        Path::new(".")
    } else {
        Path::new(folder)
    };
    let Ok(entries) = std::fs::read_dir(listed) else {
        return Vec::new();
    };
    let mut found: Vec<String> = entries
        .filter_map(Result::ok)
        .filter_map(|entry| {
            let name = entry.file_name().into_string().ok()?;
            if !name.starts_with(prefix) || (name.starts_with('.') && !prefix.starts_with('.')) {
                return None;
            }
            let is_dir = entry.path().is_dir();
            let wanted = match kind {
                PathKind::Folder => is_dir,
                PathKind::File(_, extensions) => {
                    is_dir
                        || Path::new(&name)
                            .extension()
                            .and_then(|e| e.to_str())
                            .is_some_and(|e| extensions.iter().any(|x| x.eq_ignore_ascii_case(e)))
                }
            };
            wanted.then(|| format!("{folder}{name}{}", if is_dir { "/" } else { "" }))
        })
        .collect();
    found.sort();
    found
}

/// The longest text every one of `candidates` starts with (`None` without candidates).
#[must_use]
pub fn common_prefix(candidates: &[String]) -> Option<String> {
    let first = candidates.first()?;
    let mut end = first.len();
    for other in &candidates[1..] {
        end = first
            .char_indices()
            .zip(other.chars())
            .find(|((_, a), b)| a != b)
            .map_or(end.min(other.len()), |((i, _), _)| i)
            .min(end);
    }
    Some(first[..end].to_owned())
}

/// Puts the text cursor of the text field `id` at the end of `text`.
fn cursor_to_end(ctx: &egui::Context, id: egui::Id, text: &str) {
    if let Some(mut state) = egui::TextEdit::load_state(ctx, id) {
        let end = egui::text::CCursor::new(text.chars().count());
        state
            .cursor
            .set_char_range(Some(egui::text::CCursorRange::one(end)));
        state.store(ctx, id);
    }
}

/// A labelled single-line path field `width` points wide, with completion.
pub fn path_field(
    ui: &mut egui::Ui,
    label: &str,
    text: &mut String,
    kind: PathKind,
    width: f32,
) -> egui::Response {
    let id = ui.make_persistent_id(("path-field", label));
    let listing_id = id.with("listing");
    // Tab completes instead of moving the focus on.
    if ui.memory(|m| m.has_focus(id))
        && ui.input_mut(|i| i.consume_key(Modifiers::NONE, Key::Tab))
        && let Some(prefix) = common_prefix(&completions(text, kind))
        && prefix.len() > text.len()
    {
        *text = prefix;
        cursor_to_end(ui.ctx(), id, text);
    }
    let response = ui
        .horizontal(|ui| {
            let shown = ui.label(label);
            ui.add(egui::TextEdit::singleline(text).id(id).desired_width(width))
                .labelled_by(shown.id)
        })
        .inner;
    // Listed while the field is in use, and for the frame after it lost the focus to a
    // click on one of the completions (which would otherwise vanish under the click).
    let was_listing = ui.data(|d| d.get_temp::<bool>(listing_id).unwrap_or(false));
    let focused = response.has_focus();
    let listing = focused || (was_listing && response.lost_focus());
    ui.data_mut(|d| d.insert_temp(listing_id, focused));
    if listing && !text.is_empty() {
        let found = completions(text, kind);
        let exact = found.len() == 1 && found[0] == *text;
        if !found.is_empty() && !exact {
            ui.indent(id.with("completions"), |ui| {
                for candidate in found.iter().take(MAX_COMPLETIONS) {
                    if ui.small_button(candidate).clicked() {
                        text.clone_from(candidate);
                        ui.memory_mut(|m| m.request_focus(id));
                        cursor_to_end(ui.ctx(), id, text);
                    }
                }
                if found.len() > MAX_COMPLETIONS {
                    ui.weak(format!("and {} more", found.len() - MAX_COMPLETIONS));
                }
            });
        }
    }
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn completes_folders_and_wanted_files_and_their_common_part() {
        let dir = tempfile::tempdir().expect("tempdir");
        for folder in ["seq-apple", "seq-apricot", ".hidden"] {
            std::fs::create_dir(dir.path().join(folder)).expect("mkdir");
        }
        std::fs::write(dir.path().join("seq-labels.json"), "{}").expect("write");
        std::fs::write(dir.path().join("seq-notes.txt"), "").expect("write");
        let root = format!("{}/", dir.path().display());
        let typed = format!("{root}seq-a");
        let folders = completions(&typed, PathKind::Folder);
        assert_eq!(
            folders,
            vec![format!("{root}seq-apple/"), format!("{root}seq-apricot/")]
        );
        assert_eq!(common_prefix(&folders), Some(format!("{root}seq-ap")));
        let files = completions(
            &format!("{root}seq-"),
            PathKind::File("COCO JSON", &["json"]),
        );
        assert_eq!(
            files,
            vec![
                format!("{root}seq-apple/"),
                format!("{root}seq-apricot/"),
                format!("{root}seq-labels.json"),
            ]
        );
        assert!(
            completions(&root, PathKind::Folder)
                .iter()
                .all(|c| !c.contains(".hidden"))
        );
        assert_eq!(
            completions(&format!("{root}.h"), PathKind::Folder),
            vec![format!("{root}.hidden/")]
        );
        assert!(completions("/no/such/folder/x", PathKind::Folder).is_empty());
        if let Some(home) = std::env::var_os("HOME") {
            let home = home.to_string_lossy().into_owned();
            assert_eq!(expand_home("~/data"), format!("{home}/data"));
            assert_eq!(expand_home("~"), home);
        }
        assert_eq!(expand_home("~user/data"), "~user/data");
        assert_eq!(expand_home("/a/~/b"), "/a/~/b");
        assert_eq!(common_prefix(&[]), None);
    }
}
