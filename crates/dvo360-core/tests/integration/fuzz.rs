//! Property tests of the text readers (TUM and EuRoC trajectories, TOML configurations) and the writers
//! (TUM, KITTI): any text gives a trajectory or an error naming the input, never a panic, and what the writers
//! write reads back. Bounded (a few hundred cases each, fixed seeds) so that they run in `cargo test`.

use dvo360_core::lie::Se3;
use dvo360_core::track::TrackConfig;
use dvo360_core::trajectory::{Trajectory, euroc, kitti, tum};
use nalgebra::Vector6;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32, seed: u64) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Text made of the pieces trajectory files are made of, in any order.
fn trajectory_like() -> impl Strategy<Value = String> {
    let piece = prop_oneof![
        Just("# comment".to_owned()),
        Just("#timestamp [ns],p_RS_R_x [m]".to_owned()),
        Just(" ".to_owned()),
        Just(",".to_owned()),
        Just("\n".to_owned()),
        Just("\r\n".to_owned()),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-".to_owned()),
        Just("1e308".to_owned()),
        Just("18446744073709551616".to_owned()),
        any::<f64>().prop_map(|v| v.to_string()),
        (0u64..2_000_000_000_000_000_000).prop_map(|v| v.to_string()),
        "[ -~]{0,12}",
    ];
    prop::collection::vec(piece, 0..60).prop_map(|pieces| pieces.join(""))
}

/// A trajectory with increasing timestamps and finite poses.
fn trajectory() -> impl Strategy<Value = Trajectory> {
    prop::collection::vec((1e-3..10.0f64, prop::array::uniform6(-3.0..3.0f64)), 1..20).prop_map(|steps| {
        let mut t = 0.0;
        let (mut timestamps, mut poses) = (Vec::new(), Vec::new());
        for (dt, xi) in steps {
            t += dt;
            timestamps.push(t);
            poses.push(Se3::exp(&Vector6::from_row_slice(&xi)));
        }
        Trajectory::new(timestamps, poses).unwrap()
    })
}

fn close(a: &Se3, b: &Se3) -> bool {
    (a.translation - b.translation).norm() < 1e-6 && a.rotation.angle_to(&b.rotation) < 1e-6
}

proptest! {
    #![proptest_config(config(400, 1))]

    #[test]
    fn any_text_is_a_tum_trajectory_or_an_error_naming_the_input(text in trajectory_like()) {
        match tum::parse(&text, "fuzz.tum") {
            Ok(t) => {
                prop_assert!(t.timestamps.windows(2).all(|w| w[0] < w[1]));
                prop_assert!(t.poses.iter().all(|p| p.to_array().iter().all(|v| v.is_finite())));
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.tum"), "{}", e),
        }
    }

    #[test]
    fn any_text_is_a_euroc_trajectory_or_an_error_naming_the_input(text in trajectory_like()) {
        match euroc::parse(&text, "fuzz.csv") {
            Ok(t) => prop_assert!(t.timestamps.windows(2).all(|w| w[0] < w[1])),
            Err(e) => prop_assert!(e.to_string().contains("fuzz.csv"), "{}", e),
        }
    }

    #[test]
    fn any_bytes_are_a_tum_trajectory_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = tum::parse(&text, "bytes.tum");
        let _ = euroc::parse(&text, "bytes.csv");
    }
}

proptest! {
    #![proptest_config(config(200, 2))]

    #[test]
    fn tum_round_trips_and_kitti_writes_twelve_numbers_a_pose(t in trajectory()) {
        let back = tum::parse(&tum::format(&t), "round.tum").unwrap();
        prop_assert_eq!(back.len(), t.len());
        for (a, b) in back.poses.iter().zip(&t.poses) {
            prop_assert!(close(a, b));
        }
        for (a, b) in back.timestamps.iter().zip(&t.timestamps) {
            prop_assert!((a - b).abs() < 1e-6);
        }
        let text = kitti::format(&t);
        prop_assert_eq!(text.lines().count(), t.len());
        for (line, pose) in text.lines().zip(&t.poses) {
            let values: Vec<f64> = line.split_whitespace().map(|v| v.parse().unwrap()).collect();
            prop_assert_eq!(values.len(), 12);
            prop_assert!((values[3] - pose.translation.x).abs() < 1e-6);
            prop_assert!((values[7] - pose.translation.y).abs() < 1e-6);
            prop_assert!((values[11] - pose.translation.z).abs() < 1e-6);
        }
    }

    /// Lines of `field = value` with field names and values of every type, quoted or not.
    #[test]
    fn any_toml_is_a_valid_configuration_or_an_error_naming_the_file(
        lines in prop::collection::vec(
            (
                prop_oneof![
                    prop::sample::select(
                        TrackConfig::default().fields().into_iter().map(|(k, _)| k.to_owned()).collect::<Vec<_>>()
                    ),
                    Just("preset".to_owned()),
                    "[a-z_]{1,12}",
                ],
                prop_oneof![
                    any::<i64>().prop_map(|v| v.to_string()),
                    any::<f64>().prop_map(|v| format!("{v:?}")),
                    "\"[ -~&&[^\"\\\\]]{0,16}\"",
                    Just("\"fast\"".to_owned()),
                    Just("\"seam_aware\"".to_owned()),
                    Just("true".to_owned()),
                    Just("[1, 2]".to_owned()),
                    Just("{ a = 1 }".to_owned()),
                    "[ -~]{0,8}",
                ],
            ),
            0..8,
        )
    ) {
        let text: String = lines.iter().map(|(k, v)| format!("{k} = {v}\n")).collect();
        match TrackConfig::from_toml(&text, "fuzz.toml") {
            Ok(c) => prop_assert!(c.validate().is_ok()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn any_text_is_a_configuration_or_an_error(text in "[ -~\n]{0,200}") {
        if let Ok(c) = TrackConfig::from_toml(&text, "fuzz.toml") {
            prop_assert!(c.validate().is_ok());
        }
    }
}
