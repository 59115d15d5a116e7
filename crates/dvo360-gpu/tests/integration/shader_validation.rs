//! Every `.wgsl` file under `shaders/` parses and validates with naga, without a device.

use std::path::{Path, PathBuf};

/// The crate's `shaders/` (a link to the repository's in a checkout, the files in a package), else the
/// repository's, as the build script finds them.
fn shader_dir() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let own = manifest.join("shaders");
    if own.is_dir() {
        own
    } else {
        manifest.join("../../shaders")
    }
}

#[test]
fn every_shader_validates() {
    let dir = shader_dir();
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "wgsl") {
            continue;
        }
        let source = std::fs::read_to_string(&path).unwrap();
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
        count += 1;
    }
    assert!(
        count >= 3,
        "expected the 3 shaders in {}, found {count}",
        dir.display()
    );
}

#[test]
fn the_embedded_sources_are_the_files() {
    let dir = shader_dir();
    for (name, embedded) in [
        ("ba_assembly.wgsl", dvo360_gpu::BA_ASSEMBLY_WGSL),
        ("ba_schur.wgsl", dvo360_gpu::BA_SCHUR_WGSL),
        ("ba_retract.wgsl", dvo360_gpu::BA_RETRACT_WGSL),
    ] {
        assert_eq!(
            std::fs::read_to_string(dir.join(name)).unwrap(),
            embedded,
            "{name}"
        );
    }
}
