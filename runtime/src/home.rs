//! Where NightHawk's files that are not in the binary live (`.venv`, `models/`, `tools/`), found
//! at run time so that an installed binary (a Jetson, a `.deb`) works as well as one in its
//! checkout.
//!
//! The places, in order: beside the executable (its directory and those above it, which is the
//! checkout for `target/*/nighthawk`, and `<prefix>/share/nighthawk` for `<prefix>/bin/nighthawk`),
//! then `$NIGHTHAWK_HOME`, then the working directory and those above it (a checkout the
//! command runs in).

use std::path::{Path, PathBuf};

/// The variable that names a NightHawk home explicitly.
pub const HOME_VARIABLE: &str = "NIGHTHAWK_HOME";

/// A file of the NightHawk home that none of the places has.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "cannot find {relative}; looked at {}. Run tools/setup in the NightHawk checkout, or set \
     {HOME_VARIABLE} to the checkout (or to the install's share/nighthawk)",
    .tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
)]
pub struct NotFound {
    pub relative: PathBuf,
    pub tried: Vec<PathBuf>,
}

fn with_ancestors(start: &Path) -> impl Iterator<Item = PathBuf> + '_ {
    start.ancestors().map(Path::to_path_buf)
}

/// Every candidate home, in the order they are tried, without duplicates.
pub fn candidates() -> Vec<PathBuf> {
    let mut homes = Vec::new();
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.canonicalize().ok())
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
    {
        for dir in with_ancestors(&exe_dir) {
            homes.push(dir.join("share/nighthawk"));
            homes.push(dir);
        }
    }
    if let Some(home) = std::env::var_os(HOME_VARIABLE) {
        homes.push(PathBuf::from(home));
    }
    if let Ok(cwd) = std::env::current_dir() {
        homes.extend(with_ancestors(&cwd));
    }
    let mut unique = Vec::new();
    for home in homes {
        if !unique.contains(&home) {
            unique.push(home);
        }
    }
    unique
}

/// `relative` (e.g. `tools/experiment/evaluate.py`) in the first home that has it.
pub fn find(relative: impl AsRef<Path>) -> Result<PathBuf, NotFound> {
    find_in(&candidates(), relative.as_ref())
}

fn find_in(homes: &[PathBuf], relative: &Path) -> Result<PathBuf, NotFound> {
    let tried: Vec<PathBuf> = homes.iter().map(|home| home.join(relative)).collect();
    tried
        .iter()
        .find(|path| path.exists())
        .cloned()
        .ok_or_else(|| NotFound {
            relative: relative.to_path_buf(),
            tried,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_home_with_the_file_wins_and_a_miss_names_every_place_tried() {
        let root = tempfile::tempdir().expect("temp dir");
        let (first, second) = (root.path().join("a"), root.path().join("b"));
        std::fs::create_dir_all(second.join("tools")).expect("dir");
        std::fs::write(second.join("tools/x.py"), "").expect("file");
        let homes = [first.clone(), second.clone()];
        assert_eq!(
            find_in(&homes, Path::new("tools/x.py")),
            Ok(second.join("tools/x.py"))
        );
        let miss = find_in(&homes, Path::new("tools/y.py")).expect_err("nowhere");
        assert_eq!(
            miss.tried,
            vec![first.join("tools/y.py"), second.join("tools/y.py")]
        );
        let message = miss.to_string();
        assert!(message.contains(HOME_VARIABLE), "{message}");
        assert!(
            message.contains(&first.join("tools/y.py").display().to_string()),
            "{message}"
        );
    }

    #[test]
    fn candidates_start_beside_the_executable_and_include_the_working_directory() {
        let homes = candidates();
        let exe_dir = std::env::current_exe()
            .and_then(|exe| exe.canonicalize())
            .expect("the test binary")
            .parent()
            .expect("a directory")
            .to_path_buf();
        assert_eq!(homes.first(), Some(&exe_dir.join("share/nighthawk")));
        assert!(homes.contains(&std::env::current_dir().expect("cwd")));
    }
}
