//! What a batch keeps of each item (`<item>/item.json`, written last and atomically, so that its presence
//! means every file of the item is there) and the summary over all items (`summary.csv`, `summary.json`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::Item;

/// The record of an item, in its folder.
pub const RECORD_FILE: &str = "item.json";
/// The summary tables, in the batch's folder.
pub const SUMMARY_CSV: &str = "summary.csv";
/// The summary as JSON, in the batch's folder.
pub const SUMMARY_JSON: &str = "summary.json";

/// How an item ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every frame was tracked and every file written.
    Completed,
    /// The input broke off (a truncated video, an unreadable frame): the frames before it were tracked and
    /// written; the error says where.
    Partial,
    /// Nothing could be tracked (a missing or unreadable input, bad settings); the error says why.
    Failed,
    /// No record yet: not run, or stopped mid-item.
    Pending,
}

impl Status {
    /// `completed`, `partial`, `failed` or `pending`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Completed => "completed",
            Self::Partial => "partial",
            Self::Failed => "failed",
            Self::Pending => "pending",
        }
    }
}

/// A span of lost frames.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LostSpan {
    /// Its first frame (0-based).
    pub first_frame: usize,
    /// Its last frame.
    pub last_frame: usize,
    /// Timestamp of its first frame, seconds.
    pub start_s: f64,
    /// Timestamp of its last frame, seconds.
    pub end_s: f64,
}

/// What is kept of one item: its row of the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ItemRecord {
    /// The item's name (its folder).
    pub name: String,
    /// Its input.
    pub input: PathBuf,
    /// How it ended.
    pub status: Status,
    /// Frames tracked.
    pub frames: usize,
    /// Wall time of the item, seconds (loading the model included).
    pub seconds: f64,
    /// Frames tracked per second of wall time.
    pub frames_per_second: f64,
    /// Frames in the lost state.
    pub lost_frames: usize,
    /// Frames in the degraded state.
    pub degraded_frames: usize,
    /// The spans of lost frames.
    pub lost_spans: Vec<LostSpan>,
    /// ATE RMSE after Sim(3) alignment, when ground truth was given and the evaluation succeeded.
    pub ate_rmse: Option<f64>,
    /// The same as a percentage of the ground truth's path length.
    pub ate_percent: Option<f64>,
    /// Why the item failed or broke off (or why its evaluation failed).
    pub error: Option<String>,
}

impl ItemRecord {
    /// The record of an item that could not run, or has not.
    #[must_use]
    pub fn without_frames(item: &Item, status: Status, error: Option<String>) -> Self {
        Self {
            name: item.name.clone(),
            input: item.input.clone(),
            status,
            frames: 0,
            seconds: 0.0,
            frames_per_second: 0.0,
            lost_frames: 0,
            degraded_frames: 0,
            lost_spans: Vec::new(),
            ate_rmse: None,
            ate_percent: None,
            error,
        }
    }
}

/// The folder of `item` in the batch folder `out`.
#[must_use]
pub fn item_dir(out: &Path, item: &Item) -> PathBuf {
    out.join(&item.name)
}

/// Writes `record` into `dir` atomically: to a temporary name first, then renamed, so that a reader (or a
/// resumed batch) sees the whole record or none.
///
/// # Errors
/// The file cannot be written or renamed.
pub fn write_record(dir: &Path, record: &ItemRecord) -> Result<()> {
    let text = serde_json::to_string_pretty(record).context("formatting the item record")?;
    write_atomic(&dir.join(RECORD_FILE), &(text + "\n"))
}

/// The record in `dir`, if there is a readable one.
#[must_use]
pub fn read_record(dir: &Path) -> Option<ItemRecord> {
    let text = std::fs::read_to_string(dir.join(RECORD_FILE)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether `item` must run: it has no record, or `retry_failed` is set and its record is a failure (or a
/// partial run).
#[must_use]
pub fn needs_run(out: &Path, item: &Item, retry_failed: bool) -> bool {
    match read_record(&item_dir(out, item)) {
        None => true,
        Some(record) => match record.status {
            Status::Completed => false,
            Status::Partial | Status::Failed => retry_failed,
            Status::Pending => true,
        },
    }
}

/// Writes `text` to `path` through a temporary file in the same folder and a rename.
///
/// # Errors
/// The temporary file cannot be written or renamed.
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let mut temporary = path.as_os_str().to_owned();
    temporary.push(format!(".{}.tmp", std::process::id()));
    let temporary = PathBuf::from(temporary);
    std::fs::write(&temporary, text).with_context(|| format!("writing {}", temporary.display()))?;
    std::fs::rename(&temporary, path).with_context(|| format!("writing {}", path.display()))
}

/// Counts of items by status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Items completed.
    pub completed: usize,
    /// Items that broke off with their frames so far.
    pub partial: usize,
    /// Items that failed.
    pub failed: usize,
    /// Items not run yet.
    pub pending: usize,
}

/// The summary of a batch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Items by status.
    pub counts: Counts,
    /// Every item in the batch's order.
    pub items: Vec<ItemRecord>,
}

impl Summary {
    /// The summary of `items` from their records under `out` (an item without one is pending).
    #[must_use]
    pub fn collect(out: &Path, items: &[Item]) -> Self {
        let records: Vec<ItemRecord> = items
            .iter()
            .map(|item| {
                read_record(&item_dir(out, item))
                    .unwrap_or_else(|| ItemRecord::without_frames(item, Status::Pending, None))
            })
            .collect();
        let mut counts = Counts::default();
        for r in &records {
            *match r.status {
                Status::Completed => &mut counts.completed,
                Status::Partial => &mut counts.partial,
                Status::Failed => &mut counts.failed,
                Status::Pending => &mut counts.pending,
            } += 1;
        }
        Self {
            counts,
            items: records,
        }
    }

    /// Writes `summary.csv` and `summary.json` into `out`, each atomically.
    ///
    /// # Errors
    /// A file cannot be written.
    pub fn write(&self, out: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).context("formatting the summary")?;
        write_atomic(&out.join(SUMMARY_JSON), &(json + "\n"))?;
        write_atomic(&out.join(SUMMARY_CSV), &self.csv()?)
    }

    /// The summary as CSV: a header row, then a row per item; lost spans as `first-last` frame ranges
    /// separated by `;`.
    ///
    /// # Errors
    /// Formatting fails (it does not for these fields).
    pub fn csv(&self) -> Result<String> {
        let mut writer = csv::Writer::from_writer(Vec::new());
        writer.write_record([
            "name",
            "input",
            "status",
            "frames",
            "seconds",
            "frames_per_second",
            "lost_frames",
            "degraded_frames",
            "lost_spans",
            "ate_rmse",
            "ate_percent",
            "error",
        ])?;
        let optional = |v: Option<f64>| v.map(|v| format!("{v:.6}")).unwrap_or_default();
        for r in &self.items {
            let spans: Vec<String> = r
                .lost_spans
                .iter()
                .map(|s| format!("{}-{}", s.first_frame, s.last_frame))
                .collect();
            writer.write_record([
                r.name.clone(),
                r.input.display().to_string(),
                r.status.name().to_owned(),
                r.frames.to_string(),
                format!("{:.3}", r.seconds),
                format!("{:.3}", r.frames_per_second),
                r.lost_frames.to_string(),
                r.degraded_frames.to_string(),
                spans.join(";"),
                optional(r.ate_rmse),
                optional(r.ate_percent),
                r.error.clone().unwrap_or_default(),
            ])?;
        }
        let bytes = writer.into_inner().context("formatting the summary table")?;
        String::from_utf8(bytes).context("formatting the summary table")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::ItemSettings;

    fn item(name: &str) -> Item {
        Item {
            name: name.to_owned(),
            input: PathBuf::from(format!("/in/{name}.mp4")),
            gt: None,
            settings: ItemSettings::default(),
        }
    }

    #[test]
    fn records_round_trip_and_decide_what_runs_again() {
        let out = std::env::temp_dir().join(format!("dvo360-app-record-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let (a, b, c) = (item("a"), item("b"), item("c"));
        for (it, status) in [(&a, Status::Completed), (&b, Status::Failed)] {
            let dir = item_dir(&out, it);
            std::fs::create_dir_all(&dir).unwrap();
            let mut record = ItemRecord::without_frames(it, status, Some("bad, \"quoted\"\nline".into()));
            record.lost_spans.push(LostSpan {
                first_frame: 3,
                last_frame: 9,
                start_s: 0.1,
                end_s: 0.3,
            });
            write_record(&dir, &record).unwrap();
            assert_eq!(read_record(&dir), Some(record));
        }
        assert!(!needs_run(&out, &a, true));
        assert!(!needs_run(&out, &b, false) && needs_run(&out, &b, true));
        assert!(needs_run(&out, &c, false));
        // A torn record counts as none.
        std::fs::create_dir_all(item_dir(&out, &c)).unwrap();
        std::fs::write(item_dir(&out, &c).join(RECORD_FILE), "{\"name\": ").unwrap();
        assert!(needs_run(&out, &c, false));

        let summary = Summary::collect(&out, &[a, b, c]);
        assert_eq!(
            summary.counts,
            Counts {
                completed: 1,
                partial: 0,
                failed: 1,
                pending: 1
            }
        );
        summary.write(&out).unwrap();
        let text = std::fs::read_to_string(out.join(SUMMARY_CSV)).unwrap();
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 3);
        assert_eq!(&rows[1][2], "failed");
        assert_eq!(&rows[1][8], "3-9");
        assert_eq!(&rows[1][11], "bad, \"quoted\"\nline");
        assert_eq!(&rows[2][2], "pending");
        let back: Summary =
            serde_json::from_str(&std::fs::read_to_string(out.join(SUMMARY_JSON)).unwrap()).unwrap();
        assert_eq!(back, summary);
        // No temporary file is left behind.
        assert!(
            std::fs::read_dir(&out).unwrap().all(|e| !e
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".tmp"))
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
