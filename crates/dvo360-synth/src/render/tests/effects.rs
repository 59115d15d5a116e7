//! The camera effects: vignetting, the seam, the holder at the nadir, sensor noise, and their checks.

use super::*;

fn effect_renderer(effects: Effects) -> Renderer {
    Renderer::new(RenderSettings {
        width: 128,
        height: 64,
        supersampling: Supersampling::Off,
        effects,
        seed: 5,
        ..RenderSettings::default()
    })
    .unwrap()
}

/// Mean brightness of the pixels whose bearing lies within `band` of the given `|z|` range of the bearing.
fn mean_where(frame: &Frame, keep: impl Fn(f64, f64) -> bool) -> f64 {
    let (w, h) = (frame.width, frame.height);
    let (mut sum, mut n) = (0.0, 0);
    for y in 0..h {
        let lat = FRAC_PI_2 - (y as f64 + 0.5) / h as f64 * PI;
        for x in 0..w {
            let lon = (x as f64 + 0.5) / w as f64 * 2.0 * PI - PI;
            if keep(lon, lat) {
                sum += frame.rgb[3 * (y * w + x)..3 * (y * w + x) + 3]
                    .iter()
                    .map(|&v| f64::from(v))
                    .sum::<f64>();
                n += 3;
            }
        }
    }
    sum / f64::from(n)
}

#[test]
fn camera_effects_do_what_they_say() {
    let scene = Scene::new(SceneKind::Hall, 4);
    let motion = ProceduralMotion::new(&scene, MotionKind::Easy, 4);
    let clean = effect_renderer(Effects::default()).render_frame(&scene, &motion, 3);
    // No effect: exactly the plain frame.
    assert_eq!(
        clean,
        effect_renderer(Effects::default()).render_frame(&scene, &motion, 3)
    );
    let ratio =
        |frame: &Frame, keep: &dyn Fn(f64, f64) -> bool| mean_where(frame, keep) / mean_where(&clean, keep);
    let centre = |lon: f64, lat: f64| lat.cos() * lon.cos() > 0.95;
    let edge = |lon: f64, lat: f64| (lat.cos() * lon.cos()).abs() < 0.1;

    let vignetted = effect_renderer(Effects {
        vignetting: Some(0.5),
        ..Effects::default()
    })
    .render_frame(&scene, &motion, 3);
    assert!(
        ratio(&vignetted, &centre) > 0.97,
        "centre {}",
        ratio(&vignetted, &centre)
    );
    let e = ratio(&vignetted, &edge);
    assert!((0.45..0.62).contains(&e), "edge {e}");

    let seam = Seam {
        mismatch: 0.2,
        band_deg: 2.0,
        shift_px: 1,
    };
    let seamed = effect_renderer(Effects {
        seam: Some(seam),
        ..Effects::default()
    })
    .render_frame(&scene, &motion, 3);
    let front = |lon: f64, lat: f64| lat.cos() * lon.cos() > 0.2;
    let rear = |lon: f64, lat: f64| lat.cos() * lon.cos() < -0.2;
    assert!(ratio(&seamed, &front) > 0.99 && ratio(&seamed, &front) < 1.01);
    assert!(
        (1.15..1.22).contains(&ratio(&seamed, &rear)),
        "rear {}",
        ratio(&seamed, &rear)
    );

    let nadir = Nadir {
        radius_deg: 20.0,
        range: 0.5,
    };
    let r = effect_renderer(Effects {
        nadir: Some(nadir),
        ..Effects::default()
    });
    let (a, b) = (
        r.render_frame(&scene, &motion, 3),
        r.render_frame(&scene, &motion, 40),
    );
    let bottom = 64 * 128 - 128..64 * 128;
    assert!(
        a.inverse_range[bottom.clone()]
            .iter()
            .all(|&d| (d - 2.0).abs() < 1e-6)
    );
    // The holder moves with the camera: the same pixels at another pose.
    assert_eq!(a.rgb[3 * bottom.start..], b.rgb[3 * bottom.start..]);
    assert_eq!(
        a.inverse_range[..64 * 64],
        clean.inverse_range[..64 * 64],
        "the upper half is untouched"
    );

    let noise = Noise { read: 3.0, shot: 0.0 };
    let r = effect_renderer(Effects {
        noise: Some(noise),
        ..Effects::default()
    });
    let noisy = r.render_frame(&scene, &motion, 3);
    assert_eq!(noisy, r.render_frame(&scene, &motion, 3), "deterministic");
    let diffs: Vec<f64> = noisy
        .rgb
        .iter()
        .zip(&clean.rgb)
        .filter(|&(_, &c)| (10..245).contains(&c))
        .map(|(&n, &c)| f64::from(n) - f64::from(c))
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let std = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
    // σ of 3 levels plus the rounding to integers (variance 1/12): within 5 % for ~24 000 samples.
    let expected = (9.0_f64 + 1.0 / 12.0).sqrt();
    assert!(
        mean.abs() < 0.1 && (std / expected - 1.0).abs() < 0.05,
        "mean {mean}, std {std}"
    );
    assert_ne!(
        noisy.rgb,
        r.render_frame(&scene, &motion, 4).rgb,
        "each frame its own noise"
    );

    let bad = Renderer::new(RenderSettings {
        effects: Effects {
            vignetting: Some(1.5),
            ..Effects::default()
        },
        ..RenderSettings::default()
    });
    assert!(bad.unwrap_err().to_string().contains("vignetting"));
}
