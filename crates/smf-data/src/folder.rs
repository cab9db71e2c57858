//! A plain folder of unlabeled pairs from a user's own rig, for self-supervised training:
//! either `left/` and `right/` sub-folders with matching file names, or `<name>_left.<ext>` /
//! `<name>_right.<ext>` files side by side.

use crate::dataset::{files_with_ext, FileDataset, SampleFiles};
use smf_core::{Error, Result};
use std::path::Path;

/// Image extensions the readers decode (lower-case).
pub const IMAGE_EXTS: [&str; 3] = ["png", "jpg", "jpeg"];

fn missing_partner(path: &Path) -> Error {
    Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "the other view of this pair is missing"))
}

/// Open a folder of unlabeled stereo pairs.
pub fn open(root: impl AsRef<Path>) -> Result<FileDataset> {
    let root = root.as_ref();
    let (ldir, rdir) = (root.join("left"), root.join("right"));
    if ldir.is_dir() != rdir.is_dir() {
        let (have, missing) = if ldir.is_dir() { (&ldir, &rdir) } else { (&rdir, &ldir) };
        return Err(Error::invalid(missing.display().to_string(), format!("no such folder, beside {}: a folder of pairs holds left/ and right/ with the same file names (or <name>_left / <name>_right files)", have.display())));
    }
    let mut samples = vec![];
    if ldir.is_dir() {
        for l in files_with_ext(&ldir, &IMAGE_EXTS)? {
            let r = rdir.join(l.file_name().expect("listed files have names"));
            if !r.is_file() {
                return Err(missing_partner(&r));
            }
            samples.push(SampleFiles { name: crate::dataset::stem(&l), left: l, right: r, ..Default::default() });
        }
    } else {
        let files = files_with_ext(root, &IMAGE_EXTS)?;
        for l in &files {
            let stem = crate::dataset::stem(l);
            let Some(base) = stem.strip_suffix("_left") else { continue };
            let ext = l.extension().expect("filtered by extension").to_string_lossy();
            let r = l.with_file_name(format!("{base}_right.{ext}"));
            if !r.is_file() {
                return Err(missing_partner(&r));
            }
            samples.push(SampleFiles { name: base.to_string(), left: l.clone(), right: r, ..Default::default() });
        }
        for r in &files {
            let stem = crate::dataset::stem(r);
            let Some(base) = stem.strip_suffix("_right") else { continue };
            if !samples.iter().any(|s| s.name == base) {
                let ext = r.extension().expect("filtered by extension").to_string_lossy();
                return Err(missing_partner(&r.with_file_name(format!("{base}_left.{ext}"))));
            }
        }
    }
    FileDataset::new("folder", root, samples)
}
