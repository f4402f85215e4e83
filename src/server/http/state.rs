//! What every HTTP handler shares: the cell, the health mirror, the dashboard's frame hub, the
//! database trips and decisions are read from, and the admin gate. A leaf.

use super::frames::Hub;
use crate::server::cell::CellHandle;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub(crate) cell: CellHandle,
    pub(crate) serving: Arc<AtomicBool>,
    pub(crate) hub: Hub,
    /// The database trips and decisions are read from, if the server has one.
    pub(crate) store: Option<crate::store::Store>,
    /// Who may swap the policy (shared with the gRPC admin service).
    pub(crate) admin: Arc<crate::server::admin_auth::AdminGate>,
}
