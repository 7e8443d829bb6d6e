// intel_tex_2's ISPC kernels are compiled C++ objects: they need the C++
// runtime at link time (its personality routine), which the crate does not
// request itself.
fn main() {
    println!("cargo:rustc-link-lib=dylib=stdc++");
}
