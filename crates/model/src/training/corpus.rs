//! A corpus: a folder with one sub-folder per class, each holding recordings (EDAT24's
//! layout, and what `evgest-acquire record` and a labelled session write).
//!
//! The dataset builder trains on a corpus and the robustness evaluation tests on one, so both
//! find the same recordings in the same order, and cut them into train and test the same
//! way ([`super::time_cut`]): the test part a robustness run perturbs is exactly the part
//! the builder kept out of training.

use std::path::{Path, PathBuf};

/// One recording and the index of its class.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Source {
    /// Index of its class in [`Corpus::classes`].
    pub class: usize,
    /// The recording's file.
    pub path: PathBuf,
}

/// The classes (in label order) and every recording of each.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Corpus {
    /// The class names (their folders' names), in label order.
    pub classes: Vec<String>,
    /// Every recording: class by class, each class's sorted by path.
    pub sources: Vec<Source>,
}

/// Why a corpus could not be found.
#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    /// A folder could not be listed.
    #[error("reading {path}: {source}")]
    Read {
        /// The folder.
        path: PathBuf,
        /// Why listing it failed.
        source: std::io::Error,
    },
    /// The corpus root (the path) holds no class folders, and no classes were named.
    #[error(
        "{0}: no class folders; expected ROOT/<class>/<name>_events.npy (or .aedat, .aedat4, .raw)"
    )]
    NoClasses(PathBuf),
    /// A class folder holds no recording.
    #[error(
        "{dir}: no recordings for class '{class}' (<name>_events.npy, <name>.aedat, \
         <name>.aedat4 or <name>.raw); record some, or leave the class out with --classes"
    )]
    Empty {
        /// The class folder.
        dir: PathBuf,
        /// The class's name.
        class: String,
    },
}

/// The recordings in one class folder, sorted: `<name>_events.npy`, `<name>.aedat4`,
/// `<name>.raw` (Prophesee), and
/// `<name>.aedat` where no `<name>_events.npy` stands beside it (EDAT24 ships both forms).
pub fn find_recordings(dir: &Path) -> Result<Vec<PathBuf>, CorpusError> {
    let read = |source| CorpusError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut found: Vec<PathBuf> = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read)? {
        let p = entry.map_err(read)?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with("_events.npy") || name.ends_with(".aedat4") || name.ends_with(".raw") {
            found.push(p);
        } else if let Some(stem) = name.strip_suffix(".aedat")
            && !dir.join(format!("{stem}_events.npy")).exists()
        {
            found.push(p);
        }
    }
    found.sort();
    Ok(found)
}

impl Corpus {
    /// Finds the corpus under `root`; `classes` empty means every sub-folder, sorted.
    pub fn find(root: &Path, classes: &[String]) -> Result<Corpus, CorpusError> {
        let mut classes = classes.to_vec();
        if classes.is_empty() {
            let read = |source| CorpusError::Read {
                path: root.to_path_buf(),
                source,
            };
            for e in std::fs::read_dir(root).map_err(read)? {
                let p = e.map_err(read)?.path();
                if p.is_dir() {
                    classes.push(p.file_name().unwrap().to_string_lossy().into_owned());
                }
            }
            classes.sort();
        }
        if classes.is_empty() {
            return Err(CorpusError::NoClasses(root.to_path_buf()));
        }
        let mut sources = Vec::new();
        for (class, name) in classes.iter().enumerate() {
            let dir = root.join(name);
            let found = find_recordings(&dir)?;
            if found.is_empty() {
                return Err(CorpusError::Empty {
                    dir,
                    class: name.clone(),
                });
            }
            sources.extend(found.into_iter().map(|path| Source { class, path }));
        }
        Ok(Corpus { classes, sources })
    }

    /// Recordings per class.
    pub fn per_class(&self) -> Vec<usize> {
        let mut n = vec![0; self.classes.len()];
        for s in &self.sources {
            n[s.class] += 1;
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_classes_and_prefers_npy_over_aedat() {
        let root = std::env::temp_dir().join(format!("evgest-corpus-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for (class, files) in [
            (
                "pick",
                &["b_events.npy", "b.aedat", "a.aedat", "notes.txt"][..],
            ),
            ("idle", &["x.aedat4", "y.raw"][..]),
        ] {
            std::fs::create_dir_all(root.join(class)).unwrap();
            for f in files {
                std::fs::write(root.join(class).join(f), b"").unwrap();
            }
        }
        let c = Corpus::find(&root, &[]).unwrap();
        assert_eq!(c.classes, vec!["idle", "pick"]);
        let names: Vec<_> = c
            .sources
            .iter()
            .map(|s| (s.class, s.path.file_name().unwrap().to_str().unwrap()))
            .collect();
        assert_eq!(
            names,
            vec![
                (0, "x.aedat4"),
                (0, "y.raw"),
                (1, "a.aedat"),
                (1, "b_events.npy")
            ]
        );
        assert_eq!(c.per_class(), vec![2, 2]);
        std::fs::create_dir_all(root.join("place")).unwrap();
        let e = Corpus::find(&root, &[]).unwrap_err().to_string();
        assert!(e.contains("no recordings for class 'place'"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
