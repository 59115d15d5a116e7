//! Every `.wgsl` file under `shaders/` parses and validates with naga, without a device.

use std::path::Path;

#[test]
fn every_shader_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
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
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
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
