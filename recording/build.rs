//! Compiles `src/jpeg_region.c` (a JPEG rectangle decoded through libjpeg-turbo's libjpeg API, see
//! `image_decode::decode_rgb8_region`) against Debian's libjpeg62-turbo, found with pkg-config. Not in the
//! browser build, which crops a scaled decode instead.

fn main() {
    println!("cargo:rerun-if-changed=src/jpeg_region.c");
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var("CARGO_CFG_TARGET_ARCH").as_deref() == Ok("wasm32") {
        return;
    }
    let libjpeg = match pkg_config::Config::new().probe("libjpeg") {
        Ok(lib) => lib,
        Err(err) => panic!(
            "libjpeg (libjpeg-turbo's libjpeg API, Debian's libjpeg62-turbo-dev) was not found by pkg-config: \
             {err}; scripts/setup installs it"
        ),
    };
    let mut build = cc::Build::new();
    build.file("src/jpeg_region.c").warnings(true).extra_warnings(true);
    for path in &libjpeg.include_paths {
        build.include(path);
    }
    build.compile("hpano_jpeg_region");
}
