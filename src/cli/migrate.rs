//! `agdrp migrate`: apply the embedded schema migrations to a database and say what changed.
//!
//! The same migrations run at the start of `agdrp serve`; this command applies them on their
//! own (before a deployment, or to create an empty database). It opens the database exactly as
//! the server does, so a bad URL or path fails here with the same message.

use crate::store::Store;
use anyhow::Context;
use clap::Args;

#[derive(Debug, Args)]
pub struct MigrateArgs {
    /// Database URL: `sqlite://PATH` (created if missing) or `postgres://USER@HOST/DB`.
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://agdrp.db")]
    pub database: String,
}

/// Applies the migrations; prints one line per migration applied and the schema version.
pub fn run(args: MigrateArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    rt.block_on(async {
        let store = Store::open(&args.database).await?;
        let applied = store.migrate().await?;
        for m in &applied {
            println!("applied migration {} ({})", m.version, m.description);
        }
        let version = store.schema_version().await?;
        match (applied.is_empty(), version) {
            (true, Some(v)) => println!("{}: up to date (schema version {v})", store.url()),
            (false, Some(v)) => println!("{}: now at schema version {v}", store.url()),
            (_, None) => println!("{}: no migrations", store.url()),
        }
        store.close().await;
        Ok(())
    })
}
