// The example needs no libtorch of its own, but in a workspace build (`cargo test --workspace`)
// its `planners` dependency is built with the `learned` feature the other members ask for, and
// then its executables link libtorch: they need its folder in their run-time search path, as
// bench's do. Built alone (`cargo build -p rust-planner-example`) it links no libtorch, and this
// only adds a search path.
include!("../../build-support/libtorch_rpath.rs");

fn main() {
    libtorch_rpath();
}
