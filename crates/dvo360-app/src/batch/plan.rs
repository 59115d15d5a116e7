//! The items of a batch: from a folder of inputs, or from a manifest (CSV, or JSON lines) that names each
//! input with its optional ground truth and settings.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

/// File extensions taken as videos when a folder is scanned (compared without case).
pub const VIDEO_EXTENSIONS: &[&str] = &[
    "mp4", "mov", "mkv", "avi", "webm", "m4v", "mts", "m2ts", "ts", "mpg", "mpeg", "insv", "360",
];

/// One input of a batch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Item {
    /// The item's name: its output folder under the batch's, unique in the batch.
    pub name: String,
    /// A video file, an image folder or a `.txt` list of images.
    pub input: PathBuf,
    /// Ground truth (TUM, or EuRoC CSV), for the ATE in the summary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt: Option<PathBuf>,
    /// Settings of this item that replace the batch's.
    #[serde(default)]
    pub settings: ItemSettings,
}

/// Per-item settings; each one given replaces the batch's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ItemSettings {
    /// A configuration preset or TOML file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    /// `FIELD=VALUE` overrides, applied after the batch's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub set: Vec<String>,
    /// The working size, `WxH`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<String>,
    /// The frame rate of an input without timestamps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
}

/// A manifest line before its paths are resolved: the JSON-lines object, or a CSV row by its header.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    path: String,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    gt: Option<String>,
    #[serde(default)]
    config: Option<String>,
    #[serde(default)]
    set: Option<SetList>,
    #[serde(default)]
    size: Option<String>,
    #[serde(default)]
    fps: Option<f64>,
}

/// `set` in a manifest: a list of `FIELD=VALUE` strings, or one string of them separated by `;`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum SetList {
    One(String),
    Many(Vec<String>),
}

impl SetList {
    fn into_vec(self) -> Vec<String> {
        match self {
            Self::One(text) => text
                .split(';')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect(),
            Self::Many(items) => items,
        }
    }
}

/// The items of `inputs`: a folder is scanned ([`scan_folder`]); a `.csv`, `.jsonl` or `.json` file is a
/// manifest ([`read_manifest`]).
///
/// # Errors
/// `inputs` does not exist or is neither a folder nor a manifest; a manifest line is malformed; two items
/// would get the same name; no item was found.
pub fn plan(inputs: &Path) -> Result<Vec<Item>> {
    let items = if inputs.is_dir() {
        scan_folder(inputs)?
    } else if inputs.is_file() {
        read_manifest(inputs)?
    } else {
        bail!(
            "{}: does not exist; expected a folder of inputs or a manifest (.csv, .jsonl)",
            inputs.display()
        );
    };
    if items.is_empty() {
        bail!(
            "{}: no inputs found; expected videos ({}), image folders, .txt image lists or rendered sequences",
            inputs.display(),
            VIDEO_EXTENSIONS.join(", ")
        );
    }
    Ok(items)
}

/// The inputs in `folder`, in natural order of their names: videos (by extension), `.txt` image lists, image
/// folders, and rendered sequences (a folder with `frames/`, whose `groundtruth.tum` becomes the item's
/// ground truth). Other files are not inputs and are passed over.
///
/// # Errors
/// The folder cannot be listed.
pub fn scan_folder(folder: &Path) -> Result<Vec<Item>> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("listing {}", folder.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort_by(|a, b| dvo360_io::natural_cmp(&file_name(a), &file_name(b)));
    let mut names = Names::default();
    let mut items = Vec::new();
    for path in entries {
        let Some((input, gt)) = classify(&path) else {
            continue;
        };
        items.push(Item {
            name: names.unique(&stem(&path)),
            input,
            gt,
            settings: ItemSettings::default(),
        });
    }
    Ok(items)
}

/// What `path` in a scanned folder is as an input: the input and its ground truth, or `None`.
fn classify(path: &Path) -> Option<(PathBuf, Option<PathBuf>)> {
    let extension = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    if path.is_file() {
        let extension = extension?;
        let is_input = extension == "txt" || VIDEO_EXTENSIONS.contains(&extension.as_str());
        return is_input.then(|| (path.to_path_buf(), None));
    }
    if !path.is_dir() {
        return None;
    }
    let frames = path.join("frames");
    if frames.is_dir() {
        let gt = path.join("groundtruth.tum");
        return Some((frames, gt.is_file().then_some(gt)));
    }
    let has_images = std::fs::read_dir(path).ok()?.filter_map(Result::ok).any(|e| {
        e.path().extension().is_some_and(|x| {
            dvo360_io::IMAGE_EXTENSIONS
                .iter()
                .any(|known| x.eq_ignore_ascii_case(known))
        })
    });
    has_images.then(|| (path.to_path_buf(), None))
}

/// Reads a manifest: CSV (`.csv`, a header row naming the columns `path` and any of `name`, `gt`, `config`,
/// `set`, `size`, `fps`) or JSON lines (`.jsonl`, `.json`: an object per line with the same keys, `set` a
/// list or a `;`-separated string). Blank lines and lines starting with `#` are skipped; relative paths are
/// taken from the manifest's folder; an item without a name is named after its input.
///
/// # Errors
/// The file cannot be read, a line is malformed (named by its line number), or two items share a name.
pub fn read_manifest(manifest: &Path) -> Result<Vec<Item>> {
    let shown = manifest.display();
    let text = std::fs::read_to_string(manifest).with_context(|| format!("reading {shown}"))?;
    let extension = manifest
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    let entries = match extension.as_deref() {
        Some("csv") => csv_entries(&text).with_context(|| format!("{shown}: a malformed CSV manifest"))?,
        Some("jsonl" | "json" | "ndjson") => json_entries(&text).with_context(|| format!("{shown}"))?,
        _ => bail!("{shown}: not a manifest; expected a folder, a .csv or a .jsonl file"),
    };
    let base = manifest.parent().unwrap_or(Path::new("."));
    let resolve = |p: &str| {
        let p = Path::new(p.trim());
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let mut names = Names::default();
    let mut items = Vec::with_capacity(entries.len());
    for (line, entry) in entries {
        if entry.path.trim().is_empty() {
            bail!("{shown}: line {line}: `path` is empty; expected an input");
        }
        let input = resolve(&entry.path);
        let name = match entry.name.as_deref().map(str::trim) {
            Some(name) if !name.is_empty() => {
                let clean = sanitise(name);
                if !names.insert(&clean) {
                    bail!("{shown}: line {line}: the name {name:?} is taken; expected a name of its own");
                }
                clean
            }
            _ => names.unique(&stem(&input)),
        };
        let non_empty = |s: Option<String>| s.filter(|s| !s.trim().is_empty());
        items.push(Item {
            name,
            input,
            gt: non_empty(entry.gt).map(|g| resolve(&g)),
            settings: ItemSettings {
                config: non_empty(entry.config),
                set: entry.set.map(SetList::into_vec).unwrap_or_default(),
                size: non_empty(entry.size),
                fps: entry.fps,
            },
        });
    }
    Ok(items)
}

/// The rows of a CSV manifest with their line numbers.
fn csv_entries(text: &str) -> Result<Vec<(usize, Entry)>> {
    let mut reader = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers = reader.headers().context("reading the header row")?.clone();
    if !headers.iter().any(|h| h == "path") {
        bail!(
            "the header row has no `path` column; expected path and any of name, gt, config, set, size, fps"
        );
    }
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record?;
        let line = record.position().map_or(0, |p| p.line());
        let mut entry: Entry = record
            .deserialize(Some(&headers))
            .with_context(|| format!("line {line}"))?;
        // An empty cell is no value.
        entry.fps = entry.fps.filter(|f| f.is_finite());
        out.push((usize::try_from(line).unwrap_or(usize::MAX), entry));
    }
    Ok(out)
}

/// The objects of a JSON-lines manifest with their line numbers.
fn json_entries(text: &str) -> Result<Vec<(usize, Entry)>> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| {
            serde_json::from_str::<Entry>(l)
                .with_context(|| {
                    format!(
                        "line {}: expected an object with `path` and any of name, gt, config, set, size, fps",
                        i + 1
                    )
                })
                .map(|e| (i + 1, e))
        })
        .collect()
}

/// Names handed out so far, to keep them unique.
#[derive(Default)]
struct Names(HashSet<String>);

impl Names {
    /// Takes `name`; false if it was taken.
    fn insert(&mut self, name: &str) -> bool {
        self.0.insert(name.to_owned())
    }

    /// `base` made safe for a folder name, with `-2`, `-3`, … appended while it is taken.
    fn unique(&mut self, base: &str) -> String {
        let base = sanitise(base);
        let mut name = base.clone();
        let mut k = 2;
        while !self.insert(&name) {
            name = format!("{base}-{k}");
            k += 1;
        }
        name
    }
}

/// `name` with every character other than letters, digits, `.`, `-` and `_` replaced by `_` (and a leading
/// `.` too, so that no name is hidden or `..`); `item` if nothing is left.
#[must_use]
pub fn sanitise(name: &str) -> String {
    let mut out: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if out.starts_with('.') {
        out.replace_range(0..1, "_");
    }
    if out.is_empty() { "item".to_owned() } else { out }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The name an input gives its item: the file stem, or for a rendered sequence's `frames` folder the
/// sequence's folder.
fn stem(path: &Path) -> String {
    let path = if path.file_name().is_some_and(|n| n == "frames") {
        path.parent().unwrap_or(path)
    } else {
        path
    };
    path.file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(label: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dvo360-app-plan-{}-{label}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_folder_gives_videos_lists_image_folders_and_sequences_in_natural_order() {
        let dir = scratch("folder");
        for f in ["walk10.mp4", "walk9.MOV", "list.txt", "notes.md", "walk9.json"] {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        std::fs::create_dir_all(dir.join("seq/frames")).unwrap();
        std::fs::write(dir.join("seq/groundtruth.tum"), b"").unwrap();
        std::fs::create_dir_all(dir.join("images")).unwrap();
        std::fs::write(dir.join("images/000.png"), b"").unwrap();
        std::fs::create_dir_all(dir.join("empty")).unwrap();
        let items = plan(&dir).unwrap();
        let names: Vec<&str> = items.iter().map(|i| i.name.as_str()).collect();
        assert_eq!(names, ["images", "list", "seq", "walk9", "walk10"]);
        assert_eq!(items[2].input, dir.join("seq/frames"));
        assert_eq!(
            items[2].gt.as_deref(),
            Some(dir.join("seq/groundtruth.tum").as_path())
        );
        assert!(items[0].gt.is_none() && items[4].gt.is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn manifests_in_csv_and_json_lines_resolve_paths_and_keep_names_unique() {
        let dir = scratch("manifest");
        let csv = dir.join("m.csv");
        std::fs::write(
            &csv,
            "path,gt,name,set,fps\n# a comment\na/walk.mp4,a/walk.tum,,patches_per_frame=32; seed=2,\nb/walk.mp4,,,,10\n/abs/x.mp4,,x y,,\n",
        )
        .unwrap();
        let items = plan(&csv).unwrap();
        assert_eq!(items.len(), 3);
        assert_eq!(
            (
                items[0].name.as_str(),
                items[1].name.as_str(),
                items[2].name.as_str()
            ),
            ("walk", "walk-2", "x_y")
        );
        assert_eq!(items[0].input, dir.join("a/walk.mp4"));
        assert_eq!(items[0].gt.as_deref(), Some(dir.join("a/walk.tum").as_path()));
        assert_eq!(items[0].settings.set, ["patches_per_frame=32", "seed=2"]);
        assert_eq!((items[0].settings.fps, items[1].settings.fps), (None, Some(10.0)));
        assert_eq!(items[2].input, Path::new("/abs/x.mp4"));

        let jsonl = dir.join("m.jsonl");
        std::fs::write(
            &jsonl,
            "{\"path\": \"v.mp4\", \"config\": \"fast\", \"set\": [\"seed=3\"], \"size\": \"256x128\"}\n\n{\"path\": \"w\", \"name\": \"v\"}\n",
        )
        .unwrap();
        let e = plan(&jsonl).unwrap_err();
        assert!(
            format!("{e:#}").contains("line 3") && format!("{e:#}").contains("taken"),
            "{e:#}"
        );
        std::fs::write(
            &jsonl,
            "{\"path\": \"v.mp4\", \"config\": \"fast\", \"set\": [\"seed=3\"], \"size\": \"256x128\"}\n",
        )
        .unwrap();
        let items = plan(&jsonl).unwrap();
        assert_eq!(items[0].settings.config.as_deref(), Some("fast"));
        assert_eq!(items[0].settings.size.as_deref(), Some("256x128"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_manifests_and_inputs_are_named() {
        let dir = scratch("bad");
        let e = plan(&dir).unwrap_err().to_string();
        assert!(e.contains("no inputs found"), "{e}");
        let e = plan(&dir.join("missing")).unwrap_err().to_string();
        assert!(e.contains("missing") && e.contains("does not exist"), "{e}");
        let csv = dir.join("m.csv");
        std::fs::write(&csv, "video,gt\na.mp4,\n").unwrap();
        let e = format!("{:#}", plan(&csv).unwrap_err());
        assert!(e.contains("m.csv") && e.contains("no `path` column"), "{e}");
        let jsonl = dir.join("m.jsonl");
        std::fs::write(&jsonl, "{\"path\": \"a.mp4\", \"colour\": 1}\n").unwrap();
        let e = format!("{:#}", plan(&jsonl).unwrap_err());
        assert!(
            e.contains("m.jsonl") && e.contains("line 1") && e.contains("colour"),
            "{e}"
        );
        let other = dir.join("m.yaml");
        std::fs::write(&other, "").unwrap();
        let e = plan(&other).unwrap_err().to_string();
        assert!(e.contains("not a manifest"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn names_are_safe_folder_names() {
        assert_eq!(sanitise("a b/c"), "a_b_c");
        assert_eq!(sanitise(".."), "_.");
        assert_eq!(sanitise(""), "item");
        assert_eq!(sanitise("Walk-1_x.y"), "Walk-1_x.y");
    }
}
