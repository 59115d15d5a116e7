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
    assert!(count >= 1, "no shaders found in {}", dir.display());
}

#[test]
fn the_embedded_source_is_the_file() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders/ba_assembly.wgsl");
    assert_eq!(
        std::fs::read_to_string(path).unwrap(),
        dvo360_gpu::BA_ASSEMBLY_WGSL
    );
}
