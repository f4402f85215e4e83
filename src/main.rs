//! The `agdrp` binary: a thin wrapper over [`agdrp::cli::main`].

fn main() -> anyhow::Result<()> {
    agdrp::cli::main()
}
