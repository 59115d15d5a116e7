//! The tracking health as the front ends show it: one line when a span of degraded or lost frames starts or
//! ends, and a table with a row per frame.

use std::fmt::Write;

use dvo360_core::track::{Cause, HealthReport, HealthState, Span, Transition};

/// The line reporting `transition`, made at the frame taken at `timestamp` seconds: a span starting
/// (`frame 22 (t = 0.733 s): tracking lost (black frame)`) or ending, and what follows it
/// (`frame 37 (t = 1.233 s): lost from frame 22 to 36 (15 frames), now degraded`).
#[must_use]
pub fn transition_message(transition: &Transition, timestamp: f64) -> String {
    let at = format!("frame {} (t = {timestamp:.3} s)", transition.frame);
    let cause = transition
        .cause
        .map(|c| format!(" ({})", c.describe()))
        .unwrap_or_default();
    match transition.ended {
        Some(span) => format!("{at}: {}, now {}{cause}", span_words(&span), transition.to.name()),
        None => format!("{at}: tracking {}{cause}", transition.to.name()),
    }
}

/// The line reporting a span still open at the end of the input, if the last frame's state is not tracking.
#[must_use]
pub fn open_span_message(report: &HealthReport) -> Option<String> {
    let last = report.frames.last()?;
    if last.state == HealthState::Tracking {
        return None;
    }
    let span = report.spans.last()?;
    (span.last + 1 == report.frames.len()).then(|| format!("{} at the end of the input", span_words(span)))
}

/// The lines reporting the jumps found on the trajectory once the run ended ([`Cause::Jump`]): one per frame,
/// `frame 30 (t = 1.000 s): degraded (jump ...)`; `timestamps` has one entry per frame.
#[must_use]
pub fn jump_messages(report: &HealthReport, timestamps: &[f64]) -> Vec<String> {
    report
        .frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.cause == Some(Cause::Jump))
        .map(|(i, f)| {
            let t = timestamps.get(i).copied().unwrap_or(f64::NAN);
            format!(
                "frame {i} (t = {t:.3} s): {} ({})",
                f.state.name(),
                Cause::Jump.describe()
            )
        })
        .collect()
}

fn span_words(span: &Span) -> String {
    let frames = span.frames();
    let plural = if frames == 1 { "" } else { "s" };
    if frames == 1 {
        format!("{} at frame {} (1 frame)", span.state.name(), span.first)
    } else {
        format!(
            "{} from frame {} to {} ({frames} frame{plural})",
            span.state.name(),
            span.first,
            span.last
        )
    }
}

/// The header of [`frames_csv`].
pub const FRAMES_CSV_HEADER: &str =
    "frame,timestamp,state,pose,cause,confidence,delta,valid_reprojections,luma_mean,black,saturated,texture";

/// A CSV table of every frame's health: its number, timestamp, state, pose source, cause, the registration
/// measurements (empty for frames not tracked after initialisation) and the image statistics.
#[must_use]
pub fn frames_csv(report: &HealthReport, timestamps: &[f64]) -> String {
    let mut out = String::with_capacity(64 * (report.frames.len() + 1));
    out.push_str(FRAMES_CSV_HEADER);
    out.push('\n');
    for (f, health) in report.frames.iter().enumerate() {
        let timestamp = timestamps.get(f).copied().unwrap_or(f64::NAN);
        let cause = health.cause.map(Cause::name).unwrap_or_default();
        let registration = health.registration.map_or_else(
            || ",,".to_owned(),
            |r| format!("{:.4},{:.4},{:.4}", r.confidence, r.delta, r.valid),
        );
        let i = &health.image;
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "{f},{timestamp:.9},{},{},{cause},{registration},{:.2},{:.4},{:.4},{:.3}",
            health.state.name(),
            health.pose.name(),
            i.mean,
            i.black,
            i.saturated,
            i.texture
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use dvo360_core::track::{FrameHealth, PoseSource, Registration};

    #[test]
    fn messages_name_the_frames_and_the_cause() {
        let start = Transition {
            frame: 22,
            from: HealthState::Tracking,
            to: HealthState::Lost,
            ended: None,
            cause: Some(Cause::Black),
        };
        assert_eq!(
            transition_message(&start, 0.7333333),
            "frame 22 (t = 0.733 s): tracking lost (black frame)"
        );
        let end = Transition {
            frame: 37,
            from: HealthState::Lost,
            to: HealthState::Degraded,
            ended: Some(Span {
                state: HealthState::Lost,
                first: 22,
                last: 36,
                cause: Some(Cause::Black),
            }),
            cause: None,
        };
        assert_eq!(
            transition_message(&end, 1.2333),
            "frame 37 (t = 1.233 s): lost from frame 22 to 36 (15 frames), now degraded"
        );
    }

    #[test]
    fn each_jump_gets_a_line() {
        let mut report = HealthReport {
            frames: vec![FrameHealth::default(); 4],
            spans: Vec::new(),
        };
        assert!(jump_messages(&report, &[0.0, 0.5, 1.0, 1.5]).is_empty());
        report.mark_jumps(&[2]);
        assert_eq!(
            jump_messages(&report, &[0.0, 0.5, 1.0, 1.5]),
            [
                "frame 2 (t = 1.000 s): degraded (jump (the camera moved several times as far as around it: frames missing?))"
            ]
        );
    }

    #[test]
    fn a_span_open_at_the_end_is_reported_and_a_closed_one_is_not() {
        let frame = |state| FrameHealth {
            state,
            ..FrameHealth::default()
        };
        let span = Span {
            state: HealthState::Lost,
            first: 1,
            last: 1,
            cause: Some(Cause::Saturated),
        };
        let mut report = HealthReport {
            frames: vec![frame(HealthState::Tracking), frame(HealthState::Lost)],
            spans: vec![span],
        };
        assert_eq!(
            open_span_message(&report).as_deref(),
            Some("lost at frame 1 (1 frame) at the end of the input")
        );
        report.frames.push(frame(HealthState::Tracking));
        assert_eq!(open_span_message(&report), None);
        assert_eq!(open_span_message(&HealthReport::default()), None);
    }

    #[test]
    fn the_table_has_a_row_per_frame_with_every_column() {
        let report = HealthReport {
            frames: vec![
                FrameHealth {
                    registration: Some(Registration {
                        confidence: 0.5,
                        delta: 0.25,
                        valid: 1.0,
                        ba_failed: false,
                    }),
                    ..FrameHealth::default()
                },
                FrameHealth {
                    state: HealthState::Lost,
                    cause: Some(Cause::Textureless),
                    pose: PoseSource::Interpolated,
                    ..FrameHealth::default()
                },
            ],
            spans: Vec::new(),
        };
        let csv = frames_csv(&report, &[0.0, 0.5]);
        let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
        let columns = FRAMES_CSV_HEADER.split(',').count();
        assert_eq!(rows.len(), 3);
        assert!(rows.iter().all(|r| r.len() == columns), "{csv}");
        assert_eq!(
            rows[1][..6],
            ["0", "0.000000000", "tracking", "tracked", "", "0.5000"]
        );
        assert_eq!(
            rows[2][..6],
            ["1", "0.500000000", "lost", "interpolated", "textureless", ""]
        );
    }
}
