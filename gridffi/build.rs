//! The shared library is installed as libgridcore.so: give it that soname, so programs linked
//! against it look for libgridcore.so at run time.
fn main() {
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.contains("linux") {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libgridcore.so");
    }
}
