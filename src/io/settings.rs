//! Where kpa keeps what outlives one sequence: the settings folder (`$KPA_CONFIG_DIR`, else
//! `$XDG_CONFIG_HOME/kpa`, else `~/.config/kpa`), with the window's recent list and the
//! user's own class schemas in `classes/`.

use std::path::PathBuf;

/// The settings folder, if one can be named.
#[must_use]
pub fn config_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("KPA_CONFIG_DIR") {
        return Some(PathBuf::from(dir));
    }
    if let Some(dir) = std::env::var_os("XDG_CONFIG_HOME") {
        return Some(PathBuf::from(dir).join("kpa"));
    }
    std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".config").join("kpa"))
}

/// The folder of the user's class schemas (`classes/` in the settings folder), read by
/// every command and the window, where the window saves new classes.
#[must_use]
pub fn user_classes_dir() -> Option<PathBuf> {
    config_dir().map(|dir| dir.join("classes"))
}
