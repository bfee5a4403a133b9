//! The workspace directory the ONNX Runtime lookup starts from is this crate's source
//! directory at build time (`env!("CARGO_MANIFEST_DIR")`). Two checkouts sharing one target
//! directory (a CI clone beside a working tree) would otherwise keep whichever built first:
//! the crate is rebuilt when cargo runs from another directory.
fn main() {
    println!("cargo:rerun-if-env-changed=PWD");
    println!("cargo:rerun-if-changed=build.rs");
}
