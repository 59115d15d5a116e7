//! Frame lists: a text file naming one image per line, optionally with its time (format in
//! [`crate::ImageSequence::from_list`]).

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// One image of a list.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Entry {
    pub(crate) path: PathBuf,
    pub(crate) timestamp: Option<f64>,
}

/// Reads and checks the list at `list`: syntax, and that every listed image exists.
pub(crate) fn read_list(list: &Path) -> Result<Vec<Entry>> {
    let text = std::fs::read_to_string(list).map_err(|source| Error::Read {
        path: list.to_path_buf(),
        source,
    })?;
    let folder = list.parent().unwrap_or(Path::new(""));
    let mut entries = Vec::new();
    let mut timestamped: Option<bool> = None;
    for (number, raw) in text.lines().enumerate() {
        let line = number + 1;
        let columns: Vec<&str> = raw
            .split_whitespace()
            .take_while(|c| !c.starts_with('#'))
            .collect();
        let syntax = |expected| Error::ListSyntax {
            list: list.to_path_buf(),
            line,
            expected,
            found: raw.trim().to_owned(),
        };
        let (name, timestamp) = match columns.as_slice() {
            [] => continue,
            [name] => (*name, None),
            [name, time] => {
                let t: f64 = time
                    .parse()
                    .map_err(|_| syntax("a timestamp in seconds in the second column (a number)"))?;
                if !t.is_finite() {
                    return Err(syntax("a finite timestamp in seconds in the second column"));
                }
                (*name, Some(t))
            }
            _ => return Err(syntax("an image path and an optional timestamp")),
        };
        match timestamped {
            None => timestamped = Some(timestamp.is_some()),
            Some(all) if all != timestamp.is_some() => {
                return Err(syntax(
                    "a timestamp on every entry or on none, as on the first entry",
                ));
            }
            Some(_) => {}
        }
        let path = folder.join(name);
        if !path.is_file() {
            return Err(Error::ListedFileMissing {
                list: list.to_path_buf(),
                line,
                path,
            });
        }
        entries.push(Entry { path, timestamp });
    }
    Ok(entries)
}
