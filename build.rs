//! Links libtorch's CUDA library when the libtorch in use has one.
//!
//! tch reaches CUDA only through symbols that libtorch_cuda.so registers at load time; nothing
//! in the binary references it, so the linker's `--as-needed` drops it and
//! `tch::Cuda::is_available()` is false even on a GPU machine. Forcing it in with
//! `--no-as-needed` (for this package's own binaries, tests and benches only — never for
//! proc-macros, which is why this is not in the bootstrap's rustflags) makes `--device cuda`
//! work wherever the CUDA wheel and a driver are present. CPU-only libtorch builds skip it.
//!
//! It also generates the gRPC code for `proto/agdrp/v1/*.proto` (tonic + prost) with the
//! vendored protoc, plus the file descriptor set that server reflection serves.

fn main() {
    compile_protos();
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=AGDRP_NO_CUDA_LINK");
    if std::env::var_os("AGDRP_NO_CUDA_LINK").is_some() {
        return;
    }
    let Some(torch) = std::env::var_os("LIBTORCH") else {
        return;
    };
    let lib = std::path::Path::new(&torch).join("lib");
    if lib.join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-search=native={}", lib.display());
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch_cuda");
        println!("cargo:rustc-link-arg=-Wl,--as-needed");
    }
}

fn compile_protos() {
    println!("cargo:rerun-if-changed=proto");
    let protoc = protoc_bin_vendored::protoc_bin_path().expect("vendored protoc");
    // Build scripts are single-threaded: setting the environment here is sound.
    std::env::set_var("PROTOC", protoc);
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("agdrp_descriptor.bin"))
        .compile_protos(
            &["proto/agdrp/v1/bs.proto", "proto/agdrp/v1/admin.proto"],
            &["proto"],
        )
        .expect("compiling proto/agdrp/v1/*.proto");
}
