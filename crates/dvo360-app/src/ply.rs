//! Coloured point clouds as binary little-endian PLY: `float x, y, z` and `uchar red, green, blue` per vertex.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};

/// Writes `points` (position in metres, RGB colour) to `path` as a binary little-endian PLY.
///
/// Positions are stored as `f32`. Points with a non-finite coordinate are left out, and the vertex count in
/// the header counts only the points written.
pub fn write_ply(path: &Path, points: &[([f64; 3], [u8; 3])]) -> Result<()> {
    let file =
        File::create(path).with_context(|| format!("cannot create the point cloud {}", path.display()))?;
    let mut out = BufWriter::new(file);
    write_points(&mut out, points)
        .and_then(|()| out.flush())
        .with_context(|| format!("cannot write the point cloud {}", path.display()))
}

/// The header and the vertex records, without the file handling.
fn write_points(out: &mut impl Write, points: &[([f64; 3], [u8; 3])]) -> std::io::Result<()> {
    let finite = |p: &&([f64; 3], [u8; 3])| p.0.iter().all(|c| c.is_finite());
    let count = points.iter().filter(finite).count();
    write!(
        out,
        "ply\n\
         format binary_little_endian 1.0\n\
         comment dvo360 point cloud\n\
         element vertex {count}\n\
         property float x\n\
         property float y\n\
         property float z\n\
         property uchar red\n\
         property uchar green\n\
         property uchar blue\n\
         end_header\n"
    )?;
    for (position, colour) in points.iter().filter(finite) {
        for &coordinate in position {
            out.write_all(&(coordinate as f32).to_le_bytes())?;
        }
        out.write_all(colour)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertex as read back: position and colour.
    type Vertex = ([f32; 3], [u8; 3]);

    /// Parses what [`write_ply`] writes: checks the header line by line, then reads the records.
    fn read_back(bytes: &[u8]) -> Vec<Vertex> {
        let end = b"end_header\n";
        let header_len = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = std::str::from_utf8(&bytes[..header_len]).unwrap();
        let lines: Vec<&str> = header.lines().collect();
        assert_eq!(lines[0], "ply");
        assert_eq!(lines[1], "format binary_little_endian 1.0");
        let count: usize = lines
            .iter()
            .find_map(|l| l.strip_prefix("element vertex "))
            .unwrap()
            .parse()
            .unwrap();
        let properties: Vec<&str> = lines.iter().filter_map(|l| l.strip_prefix("property ")).collect();
        assert_eq!(
            properties,
            [
                "float x",
                "float y",
                "float z",
                "uchar red",
                "uchar green",
                "uchar blue"
            ]
        );
        let body = &bytes[header_len..];
        assert_eq!(body.len(), count * 15, "records must fill the body exactly");
        body.chunks_exact(15)
            .map(|record| {
                let f = |i: usize| f32::from_le_bytes(record[4 * i..4 * i + 4].try_into().unwrap());
                ([f(0), f(1), f(2)], [record[12], record[13], record[14]])
            })
            .collect()
    }

    fn temp_path(label: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("dvo360-app-ply-{}-{label}.ply", std::process::id()))
    }

    #[test]
    fn round_trip_positions_and_colours() {
        let points = vec![
            ([0.0, 0.0, 0.0], [0, 0, 0]),
            ([1.5, -2.25, 1e3], [255, 128, 7]),
            ([-0.125, 3.0e-3, 42.0], [10, 20, 30]),
        ];
        let path = temp_path("round-trip");
        write_ply(&path, &points).unwrap();
        let vertices = read_back(&std::fs::read(&path).unwrap());
        std::fs::remove_file(&path).unwrap();
        assert_eq!(vertices.len(), points.len());
        for ((position, colour), (read_position, read_colour)) in points.iter().zip(&vertices) {
            assert_eq!(colour, read_colour);
            for (&a, &b) in position.iter().zip(read_position) {
                assert!((a - f64::from(b)).abs() <= a.abs() * 1e-7, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn empty_cloud_has_header_only() {
        let path = temp_path("empty");
        write_ply(&path, &[]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert!(read_back(&bytes).is_empty());
        assert!(
            std::str::from_utf8(&bytes)
                .unwrap()
                .contains("element vertex 0\n")
        );
    }

    #[test]
    fn non_finite_points_are_left_out() {
        let points = vec![
            ([f64::NAN, 0.0, 0.0], [1, 1, 1]),
            ([1.0, 2.0, 3.0], [4, 5, 6]),
            ([0.0, f64::INFINITY, 0.0], [7, 7, 7]),
        ];
        let mut bytes = Vec::new();
        write_points(&mut bytes, &points).unwrap();
        assert_eq!(read_back(&bytes), vec![([1.0, 2.0, 3.0], [4, 5, 6])]);
    }

    #[test]
    fn unwritable_path_is_named_in_the_error() {
        let path = std::env::temp_dir()
            .join("dvo360-app-ply-no-such-dir")
            .join("cloud.ply");
        let err = write_ply(&path, &[([0.0; 3], [0; 3])]).unwrap_err();
        let message = format!("{err:#}");
        assert!(message.contains("cloud.ply"), "{message}");
        assert!(message.contains("cannot create"), "{message}");
    }
}
