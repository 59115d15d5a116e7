//! Association of estimated to reference poses by timestamp.

/// Pairs `(reference index, estimate index)` of poses whose timestamps differ by at most `max_dt` seconds,
/// in increasing order of both indices. Both timestamp lists must be sorted.
///
/// The search follows evo's `associate_trajectories` with `max_diff`: every timestamp of the list with fewer
/// entries (the estimate when the lengths are equal) takes its nearest neighbour in the other list, ties
/// going to the earlier one, and is dropped when that neighbour is further than `max_dt`. A pose of the
/// longer list that two poses claim goes to the nearer of them (the earlier on a tie), so that the pairing is
/// one-to-one; that only happens when `max_dt` reaches half the frame spacing.
#[must_use]
pub fn associate(reference: &[f64], estimate: &[f64], max_dt: f64) -> Vec<(usize, usize)> {
    let estimate_longer = estimate.len() > reference.len();
    let (short, long) = if estimate_longer {
        (reference, estimate)
    } else {
        (estimate, reference)
    };
    // (short index, long index, |dt|)
    let mut matches: Vec<(usize, usize, f64)> = Vec::with_capacity(short.len());
    let (Some(&first), Some(&last)) = (long.first(), long.last()) else {
        return Vec::new();
    };
    for (i, &stamp) in short.iter().enumerate() {
        if stamp < first - max_dt || stamp > last + max_dt {
            continue;
        }
        let upper = long.partition_point(|&t| t <= stamp).min(long.len() - 1);
        let diff_upper = long[upper] - stamp;
        let diff_lower = if upper > 0 {
            stamp - long[upper - 1]
        } else {
            f64::INFINITY
        };
        let (j, dt) = if diff_upper <= max_dt && diff_upper < diff_lower {
            (upper, diff_upper)
        } else if diff_lower <= max_dt && diff_lower <= diff_upper {
            (upper - 1, diff_lower)
        } else {
            continue;
        };
        // Matches arrive in order of the long index, so a shared pose is always the last one claimed.
        match matches.last_mut() {
            Some(previous) if previous.1 == j => {
                if dt.abs() < previous.2 {
                    *previous = (i, j, dt.abs());
                }
            }
            _ => matches.push((i, j, dt.abs())),
        }
    }
    matches
        .into_iter()
        .map(|(i, j, _)| if estimate_longer { (i, j) } else { (j, i) })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::rng;
    use rand::RngExt;

    fn frames(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|i| 100.0 + dt * i as f64).collect()
    }

    #[test]
    fn identical_timestamps_pair_up() {
        let t = frames(50, 0.05);
        let pairs = associate(&t, &t, 0.01);
        assert_eq!(pairs, (0..50).map(|i| (i, i)).collect::<Vec<_>>());
    }

    #[test]
    fn gaps_and_jitter_within_the_tolerance() {
        let reference = frames(200, 0.05);
        let mut rng = rng(40);
        let mut kept = Vec::new();
        let mut estimate = Vec::new();
        for (i, &t) in reference.iter().enumerate() {
            // A gap of 20 frames and random drops elsewhere.
            if (60..80).contains(&i) || rng.random_range(0.0..1.0) < 0.1 {
                continue;
            }
            kept.push(i);
            estimate.push(t + rng.random_range(-0.009..0.009));
        }
        let pairs = associate(&reference, &estimate, 0.01);
        let expected: Vec<_> = kept.iter().enumerate().map(|(e, &r)| (r, e)).collect();
        assert_eq!(pairs, expected);
    }

    #[test]
    fn poses_beyond_the_tolerance_are_dropped() {
        let reference = frames(10, 0.1);
        let mut estimate = reference.clone();
        estimate[3] += 0.02;
        estimate[7] -= 0.0101;
        estimate[9] += 0.3;
        let pairs = associate(&reference, &estimate, 0.01);
        let expected: Vec<_> = [0, 1, 2, 4, 5, 6, 8].iter().map(|&i| (i, i)).collect();
        assert_eq!(pairs, expected);
        assert_eq!(associate(&reference, &estimate, 0.5).len(), 10);
        assert!(associate(&reference, &[], 0.01).is_empty());
        assert!(associate(&[], &reference, 0.01).is_empty());
    }

    #[test]
    fn a_denser_estimate_is_searched_from_the_reference() {
        let reference = frames(20, 0.1);
        // Three estimates per reference frame, the middle one closest.
        let estimate: Vec<f64> = reference
            .iter()
            .flat_map(|&t| [t - 0.03, t + 0.002, t + 0.03])
            .collect();
        let pairs = associate(&reference, &estimate, 0.01);
        assert_eq!(pairs, (0..20).map(|i| (i, 3 * i + 1)).collect::<Vec<_>>());
    }

    #[test]
    fn the_pairing_is_one_to_one() {
        let reference = vec![0.0, 1.0, 2.0, 3.0];
        // 0.75 and 1.125 both have reference 1.0 as their nearest neighbour; 1.125 is nearer.
        let estimate = vec![0.75, 1.125, 3.0];
        assert_eq!(associate(&reference, &estimate, 0.3), vec![(1, 1), (3, 2)]);
        // Equally near: the earlier keeps it.
        let estimate = vec![0.75, 1.25, 3.0];
        assert_eq!(associate(&reference, &estimate, 0.3), vec![(1, 0), (3, 2)]);
    }

    #[test]
    fn ties_go_to_the_earlier_neighbour() {
        let reference = vec![0.0, 0.5, 1.0, 1.5];
        let estimate = vec![0.25, 1.25];
        assert_eq!(associate(&reference, &estimate, 0.25), vec![(0, 0), (2, 1)]);
    }
}
