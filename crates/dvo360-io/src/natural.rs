//! Natural ordering of file names: runs of digits compare as numbers, so `frame2.png` sorts before
//! `frame10.png`. Zero-padded names, which the reference's plain sort expects, keep their order.

use std::cmp::Ordering;

/// Compares two names naturally. Digit runs compare by value and everything else by character; only
/// names that are otherwise equal fall back to leading zeros (`a1` < `a01`), so `f02.png` < `f2a.png`.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a, b);
    let mut padding = Ordering::Equal;
    loop {
        match (a.chars().next(), b.chars().next()) {
            (None, None) => return padding,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let (da, ra) = split_digits(a);
                let (db, rb) = split_digits(b);
                let (ta, tb) = (da.trim_start_matches('0'), db.trim_start_matches('0'));
                // Any number of digits: fewer significant digits is smaller, then lexicographic is numeric.
                let order = ta.len().cmp(&tb.len()).then_with(|| ta.cmp(tb));
                if order != Ordering::Equal {
                    return order;
                }
                padding = padding.then_with(|| da.len().cmp(&db.len()));
                (a, b) = (ra, rb);
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(&y);
                }
                (a, b) = (&a[x.len_utf8()..], &b[y.len_utf8()..]);
            }
        }
    }
}

fn split_digits(s: &str) -> (&str, &str) {
    let end = s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    s.split_at(end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_sort_by_value() {
        let mut names = vec![
            "frame10.png",
            "frame2.png",
            "frame1.png",
            "frame100.png",
            "frame02.png",
            "frame.png",
            "frame2b.png",
            "frame2a.png",
            "frame99999999999999999999999.png",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "frame.png",
                "frame1.png",
                "frame2.png",
                "frame02.png",
                "frame2a.png",
                "frame2b.png",
                "frame10.png",
                "frame100.png",
                "frame99999999999999999999999.png",
            ]
        );
    }

    #[test]
    fn zero_padded_names_keep_the_plain_order() {
        let mut names: Vec<String> = (0..120).rev().map(|i| format!("{i:06}.jpg")).collect();
        let mut plain = names.clone();
        plain.sort();
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(names, plain);
    }
}
