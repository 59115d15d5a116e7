//! Tests of loop closure: the memory (spread, places held once, the feature store), candidates, and the
//! plausibility tests of a correction.

use super::*;
use crate::net::{FeatureMaps, ModelDims};
use crate::track::config::FeaturePrecision;
use nalgebra::{UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

const M: usize = 2;

/// The heading signature of a random matching map `seed`, turned by `shift` columns.
fn signature(seed: u64, shift: usize) -> Signature {
    let (channels, h, w) = (16, 8, 32);
    let mut rng = StdRng::seed_from_u64(seed);
    let base: Vec<f32> = (0..channels * h * w)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut fmap = vec![0.0; base.len()];
    for row in 0..channels * h {
        for x in 0..w {
            fmap[row * w + (x + shift) % w] = base[row * w + x];
        }
    }
    let maps = FeatureMaps {
        height: h,
        width: w,
        fmap,
        imap: Vec::new(),
    };
    Signature::measure(&maps, channels)
}

/// `n` keyframes at `centre(k)` (camera looking along +z), frame `3 k`, each with the signature
/// `signature(k)`, all remembered but the newest `kept`; and a loop closer of `budget` bytes.
fn walk(
    n: usize,
    kept: usize,
    centre: impl Fn(usize) -> Vector3<f64>,
    signature: impl Fn(usize) -> Signature,
    budget: usize,
) -> (Keyframes, LoopCloser) {
    let mut keyframes = Keyframes::new(M);
    let patch = Patch {
        x: 1.0,
        y: 1.0,
        inverse_range: 0.5,
    };
    let mut loops = LoopCloser::with_budget(budget);
    for k in 0..n {
        let pose = Se3::new(UnitQuaternion::identity(), -centre(k));
        keyframes.push_keyframe(3 * k, pose, &[patch; M], &[[0; 3]; M]);
        loops.keep(3 * k, signature(k));
    }
    let features = FeatureRing::new(n, ModelDims::REFERENCE, M, FeaturePrecision::Bf16);
    loops.remember(&keyframes, &features, (0, n - kept), |f| f as f64 / 30.0);
    (keyframes, loops)
}

fn circle(k: usize) -> Vector3<f64> {
    // 40 keyframes a lap of radius 2: keyframe 40 is back at keyframe 0.
    let a = std::f64::consts::TAU * k as f64 / 40.0;
    Vector3::new(2.0 * a.cos(), 0.0, 2.0 * a.sin())
}

#[test]
fn a_full_memory_forgets_every_second_keyframe_and_stays_spread_along_the_path() {
    let (_, unlimited) = walk(20, 0, circle, |k| signature(k as u64, 0), usize::MAX);
    assert_eq!(unlimited.remembered(), 20);
    let each = unlimited.bytes() / 20;
    let (_, loops) = walk(20, 0, circle, |k| signature(k as u64, 0), 6 * each);
    assert!(
        loops.bytes() <= 6 * each,
        "{} bytes over {}",
        loops.bytes(),
        6 * each
    );
    let kept: Vec<usize> = loops.entries.iter().map(|e| e.keyframe).collect();
    // 20 → 10 → 5 entries, every fourth keyframe.
    assert_eq!(kept, [0, 4, 8, 12, 16]);
}

#[test]
fn a_walk_that_passes_its_places_again_remembers_each_place_once() {
    // Three laps of 40 keyframes; a place looks the same on every lap, at another heading each time.
    let place = |k: usize| signature((k % 40) as u64, 7 * (k / 40));
    let (keyframes, loops) = walk(120, 10, circle, place, usize::MAX);
    // The first lap is remembered whole; the next laps' keyframes (40..110) find their places held.
    assert_eq!(loops.remembered(), 40);
    assert_eq!(loops.known_places(), 70);
    let kept: Vec<usize> = loops.entries.iter().map(|e| e.keyframe).collect();
    assert_eq!(kept, (0..40).collect::<Vec<_>>());
    // A probe of the third lap still finds its place, on the first lap.
    let found = loops.candidate(&keyframes, 113, 10).expect("a candidate");
    assert!(found.similarity > 0.99 && found.near, "{:.3}", found.similarity);
    assert_eq!(loops.anchor_keyframes(&found), [32, 33, 34]);

    // The same pictures where the estimate puts the second lap 3 units aside (drift no loop has closed
    // yet): nothing there is near a remembered place, so every keyframe is remembered.
    let aside = |k: usize| circle(k) + Vector3::new(0.0, if k >= 40 { 3.0 } else { 0.0 }, 0.0);
    let (_, loops) = walk(120, 10, aside, place, usize::MAX);
    assert_eq!(loops.known_places(), 30, "the third lap is near the second");
    assert_eq!(loops.remembered(), 80);
    // And pictures unlike each other on every lap: nothing is held twice.
    let (_, loops) = walk(120, 10, circle, |k| signature(k as u64, 0), usize::MAX);
    assert_eq!((loops.remembered(), loops.known_places()), (110, 0));
}

#[test]
fn a_probe_back_at_an_old_place_finds_it_at_another_heading() {
    // Keyframe 41 passes keyframe 1's place again, turned by 11 columns; every other picture differs.
    let picture = |k: usize| {
        if k == 41 {
            signature(1, 11)
        } else {
            signature(k as u64, 0)
        }
    };
    let (keyframes, loops) = walk(50, 10, circle, picture, usize::MAX);
    let found = loops.candidate(&keyframes, 41, 10).expect("a candidate");
    assert!(found.similarity > 0.99 && found.near, "{:.3}", found.similarity);
    assert_eq!(loops.anchor_keyframes(&found), [0, 1, 2]);
    // The other probes pass places of the first lap too, but resemble nothing they passed.
    for probe in (40..50).filter(|&p| p != 41) {
        assert!(loops.signature_of(keyframes.frames()[probe]).is_some());
        assert!(loops.candidate(&keyframes, probe, 10).is_none(), "probe {probe}");
    }
}

#[test]
fn a_straight_walk_has_no_loop_however_alike_its_pictures() {
    // Every picture alike (a corridor of one texture), but the walk never comes back.
    let straight = |k: usize| Vector3::new(0.0, 0.0, 0.3 * k as f64);
    let (keyframes, loops) = walk(50, 10, straight, |_| signature(3, 0), usize::MAX);
    for probe in 40..50 {
        assert!(loops.candidate(&keyframes, probe, 10).is_none(), "probe {probe}");
    }
    // The same pictures on a lap: the place passed again is a candidate.
    let (keyframes, loops) = walk(50, 10, circle, |_| signature(3, 0), usize::MAX);
    assert!(loops.candidate(&keyframes, 41, 10).is_some());
}

#[test]
fn a_probe_is_due_every_settled_keyframe_out_of_reach_of_culling() {
    let (keyframes, mut loops) = walk(30, 8, circle, |k| signature(k as u64, 0), usize::MAX);
    // Keyframe index 4: culling may remove keyframe 26 of 30; the probe is keyframe 23.
    assert_eq!(loops.due(30, 4, 22, &keyframes), Some(23));
    // Its patches retired already: none.
    assert_eq!(loops.due(30, 4, 24, &keyframes), None);
    loops.probed(keyframes.frames()[23]);
    assert_eq!(loops.due(30, 4, 22, &keyframes), None);
    assert_eq!(loops.due(31, 4, 22, &keyframes), Some(24));
}

#[test]
fn a_place_whose_nearest_patches_are_far_against_the_lap_closes_no_loop() {
    // An open field: the candidate's patches 10 m away, on a 12.9 m lap. The registration cannot tell its
    // place from one a lap's width away, however small the correction.
    let (keyframes, mut loops) = walk(50, 8, circle, |k| signature(k as u64, 0), usize::MAX);
    for entry in &mut loops.entries {
        for p in &mut entry.patches {
            p.inverse_range = 0.1;
        }
    }
    let candidate = Candidate {
        entries: vec![0, 1, 2],
        similarity: 0.9,
        near: true,
    };
    let small = Sim3::new(1.0, UnitQuaternion::identity(), Vector3::new(0.1, 0.0, 0.0));
    assert!(loops.close(&keyframes, 41, &candidate, &small, 0.8).is_none());
    let record = loops.records()[0];
    assert_eq!(record.rejected, Some(LoopRejection::Implausible));
    assert!(record.reach.is_some_and(|r| r > LOOP_MAX_REACH), "{record:?}");
    assert!(
        record.baseline.is_some_and(|b| b < LOOP_MAX_BASELINE),
        "{record:?}"
    );
}

#[test]
fn implausible_corrections_are_refused_and_recorded() {
    let (keyframes, mut loops) = walk(50, 8, circle, |k| signature(k as u64, 0), usize::MAX);
    let candidate = Candidate {
        entries: vec![0, 1, 2],
        similarity: 0.9,
        near: true,
    };
    // The lap is 12.6 m long: moving the probe 5 m is more than drift explains.
    let far = Sim3::new(1.0, UnitQuaternion::identity(), Vector3::new(5.0, 0.0, 0.0));
    assert!(loops.close(&keyframes, 41, &candidate, &far, 0.8).is_none());
    let turned = Sim3::new(
        1.0,
        UnitQuaternion::from_euler_angles(0.0, 0.7, 0.0),
        Vector3::zeros(),
    );
    assert!(loops.close(&keyframes, 41, &candidate, &turned, 0.8).is_none());
    // 2.5 m is within what drift explains on that lap, but registers the probe 2.5 m from the candidate,
    // whose patches are 2 m away: no revisit of its place.
    let aside = Sim3::new(1.0, UnitQuaternion::identity(), Vector3::new(0.0, 2.5, 0.0));
    assert!(loops.close(&keyframes, 41, &candidate, &aside, 0.8).is_none());
    let records = loops.records();
    assert_eq!(records.len(), 3);
    let baseline = records[2]
        .baseline
        .expect("a registration that passed has a baseline");
    assert!((baseline - 1.25).abs() < 1e-9, "{baseline}");
    assert!(
        records
            .iter()
            .all(|r| r.rejected == Some(LoopRejection::Implausible) && !r.accepted)
    );
    assert_eq!((records[0].frame, records[0].candidate), (123, 3));

    // A small correction closes the loop: the probe moves onto the registered pose, keyframe 0 stays.
    let small = Sim3::new(
        1.02,
        UnitQuaternion::from_euler_angles(0.0, 0.01, 0.0),
        Vector3::new(0.1, 0.0, 0.05),
    );
    let corrections = loops
        .close(&keyframes, 41, &candidate, &small, 0.8)
        .expect("closed");
    assert_eq!(corrections.len(), 50);
    let moved = |k: usize| corrections[k].act(&circle(k));
    assert!((moved(0) - circle(0)).norm() < 1e-9);
    let target = small.act(&circle(41));
    assert!((moved(41) - target).norm() < 0.02, "{:?} {:?}", moved(41), target);
    // The keyframes between share the correction out: it grows along the lap rather than landing on the
    // last odometry edge.
    let shift = |k: usize| (moved(k) - circle(k)).norm();
    let along: Vec<f64> = [10, 20, 30, 36, 41].into_iter().map(shift).collect();
    assert!(along.windows(2).all(|w| w[0] < w[1]), "{along:?}");
    assert!(along[3] > 0.3 * along[4], "{along:?}");
    let closed = loops.records()[3];
    // Patches 2 m away locate the revisit to well within the 12.9 m lap: a reach of 0.16.
    assert!(
        closed.reach.is_some_and(|r| (r - 2.0 / 12.9).abs() < 0.01),
        "{closed:?}"
    );
    assert!(closed.accepted);
    // The probe registered 0.11 m from the candidate's place, a twentieth of its patches' 2 m.
    assert!(closed.baseline.is_some_and(|b| b < 0.1), "{closed:?}");
}

/// A [`FeatureStore`] the test can look into and make fail.
#[derive(Clone, Default)]
struct Shared {
    inner: std::sync::Arc<std::sync::Mutex<crate::track::MemoryFeatureStore>>,
    fail_puts: std::sync::Arc<std::sync::atomic::AtomicBool>,
    fail_gets: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Shared {
    fn blocks(&self) -> (usize, usize) {
        let inner = self.inner.lock().unwrap();
        (inner.len(), inner.bytes())
    }
}

impl FeatureStore for Shared {
    fn put(&mut self, bytes: &[u8]) -> std::io::Result<u64> {
        if self.fail_puts.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(std::io::Error::other("disk full"));
        }
        self.inner.lock().unwrap().put(bytes)
    }
    fn get(&self, key: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
        if self.fail_gets.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(std::io::Error::other("read error"));
        }
        self.inner.lock().unwrap().get(key, out)
    }
    fn remove(&mut self, key: u64) {
        self.inner.lock().unwrap().remove(key);
    }
    fn describe(&self) -> String {
        "shared".into()
    }
}

/// 50 keyframes of a circle with seeded features, keyframe 41 back at keyframe 1's place, the oldest 40
/// remembered by a loop closer of `budget` bytes with `store`.
fn remembered_walk(store: Option<Shared>, budget: usize) -> (Keyframes, LoopCloser) {
    let (n, dims) = (50, ModelDims::REFERENCE);
    let mut keyframes = Keyframes::new(M);
    let mut loops = LoopCloser::with_budget(budget);
    if let Some(store) = store {
        loops.store_in(Box::new(store));
    }
    let mut features = FeatureRing::new(n, dims, M, FeaturePrecision::Bf16);
    let mut rng = StdRng::seed_from_u64(5);
    let (h, w) = (6, 12);
    for k in 0..n {
        let pose = Se3::new(UnitQuaternion::identity(), -circle(k));
        let patch = Patch {
            x: 2.0 + k as f64 % 5.0,
            y: 2.0,
            inverse_range: 0.5,
        };
        keyframes.push_keyframe(3 * k, pose, &[patch; M], &[[0; 3]; M]);
        loops.keep(
            3 * k,
            if k == 41 {
                signature(1, 11)
            } else {
                signature(k as u64, 0)
            },
        );
        let mut wave = |n: usize| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let maps = FeatureMaps {
            height: h,
            width: w,
            fmap: wave(dims.fmap * h * w),
            imap: wave(dims.imap * h * w),
        };
        features.fill_pyramid(k, &maps).unwrap();
        features.gather(k, &maps, &[(2, 2), (7, 3)]);
    }
    loops.remember(&keyframes, &features, (0, 40), |f| f as f64 / 30.0);
    (keyframes, loops)
}

/// The encoded slots of a registration's anchors.
fn anchor_bytes(loops: &mut LoopCloser, keyframes: &Keyframes) -> Option<Vec<Vec<u8>>> {
    let candidate = loops.candidate(keyframes, 41, 10).expect("a candidate");
    let anchors = loops.anchors(&candidate, keyframes, 0.5)?;
    // A slot for each anchor and one for the probe.
    assert_eq!(anchors.features().slot_count(), 4);
    let slots = (0..3).map(|slot| {
        let mut bytes = Vec::new();
        anchors.features().encode_slot(slot, &mut bytes);
        bytes
    });
    Some(slots.collect())
}

#[test]
fn remembered_features_in_a_store_come_back_as_they_were_kept() {
    let (keyframes, mut here) = remembered_walk(None, usize::MAX);
    let expected = anchor_bytes(&mut here, &keyframes).unwrap();
    assert_eq!((here.stored_bytes(), here.store_failures()), (0, 0));

    let store = Shared::default();
    let (keyframes, mut stored) = remembered_walk(Some(store.clone()), usize::MAX);
    assert_eq!(stored.remembered(), 40);
    let (blocks, bytes) = store.blocks();
    assert_eq!((blocks, bytes), (40, stored.stored_bytes()));
    // Only the features moved: what the memory holds in all differs by their encoding's tag and lengths
    // (65 bytes a keyframe).
    assert!(
        stored.bytes().abs_diff(here.bytes()) <= 40 * 80,
        "{} {}",
        stored.bytes(),
        here.bytes()
    );
    assert_eq!(anchor_bytes(&mut stored, &keyframes).unwrap(), expected);
    assert_eq!(stored.store_description().as_deref(), Some("shared"));

    // A store that cannot give them back leaves the place unverified, counted.
    store.fail_gets.store(true, std::sync::atomic::Ordering::Relaxed);
    assert!(anchor_bytes(&mut stored, &keyframes).is_none());
    assert_eq!(stored.store_failures(), 1);
    // A new map forgets the remembered keyframes, in the store too, and keeps the store.
    stored.clear();
    assert_eq!((store.blocks(), stored.stored_bytes()), ((0, 0), 0));
    assert_eq!(stored.store_description().as_deref(), Some("shared"));

    // A store that cannot take them: they stay in memory and every registration still works.
    let full = Shared::default();
    full.fail_puts.store(true, std::sync::atomic::Ordering::Relaxed);
    let (keyframes, mut kept) = remembered_walk(Some(full.clone()), usize::MAX);
    assert_eq!(
        (kept.store_failures(), kept.stored_bytes(), full.blocks().0),
        (40, 0, 0)
    );
    assert_eq!(anchor_bytes(&mut kept, &keyframes).unwrap(), expected);

    // A full memory forgets every second keyframe from the store as well.
    let small = Shared::default();
    let (_, bounded) = remembered_walk(Some(small.clone()), 12 * (here.bytes() / 40));
    assert!(bounded.remembered() < 40);
    assert_eq!(small.blocks(), (bounded.remembered(), bounded.stored_bytes()));
}
