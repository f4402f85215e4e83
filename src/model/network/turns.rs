//! Turn restrictions (issue #26 §2: "a next hop is only ever a real connection").
//!
//! By default a vehicle arriving at an intersection may leave it by any outgoing link, U-turn
//! included — the paper's grid, and every network the project shipped before SUMO's. A network
//! may ban turns: arriving on the link `from → via`, a vehicle may not leave on `via → to` (a
//! [`BannedTurn`], the shape of OpenStreetMap's `from`-way / `via`-node / `to`-way turn
//! restriction; a SUMO network bans every turn its connections lack). A vehicle standing at an
//! intersection without having arrived on a link — at its origin — may take any outgoing link.
//!
//! With banned turns the graph a vehicle moves on is the *link* graph (a link leads to the
//! links its turns allow), so validation asks that graph to be strongly connected: every link
//! reaches every other, so no vehicle is ever stranded by a turn it may not take. Routers that
//! honour turns run their Dijkstra over links ([`crate::model::routing`]).

use super::{Network, NetworkError};
use crate::model::ids::{IntersectionId, LinkId};

/// A turn a vehicle may not take: arriving from `from` at `via`, it may not leave for `to`
/// (`to == from` bans the U-turn).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BannedTurn {
    pub from: IntersectionId,
    pub via: IntersectionId,
    pub to: IntersectionId,
}

/// The allowed turns of a network that bans some: per link, the links it may continue on and
/// the links that may continue on it.
#[derive(Clone, Debug, Default)]
pub(super) struct Turns {
    /// Per link `l`: the outgoing links of `to(l)` a vehicle arriving on `l` may take, in
    /// [`Network::outgoing`]'s order.
    after: Vec<Vec<LinkId>>,
    /// Per link `l`: the links whose vehicles may continue on `l`, in link order.
    before: Vec<Vec<LinkId>>,
    /// The banned (arriving, leaving) link pairs, sorted.
    banned: Vec<(LinkId, LinkId)>,
}

impl Network {
    /// This network with `banned` turns (none: the network unchanged). Refuses a turn that
    /// names a link the network lacks, and turns that strand a vehicle: a link every turn out
    /// of which is banned, or a link that cannot reach another one by the allowed turns.
    pub fn with_banned_turns(mut self, banned: &[BannedTurn]) -> Result<Self, NetworkError> {
        if banned.is_empty() {
            self.turns = None;
            return Ok(self);
        }
        let mut pairs = Vec::with_capacity(banned.len());
        for t in banned {
            let name = |m: IntersectionId| self.intersection(m).name.clone();
            let unknown = |a, b| NetworkError::UnknownTurn {
                turn: format!("{:?} → {:?} → {:?}", name(t.from), name(t.via), name(t.to)),
                problem: format!("there is no link {}->{}", name(a), name(b)),
            };
            let n = self.num_intersections();
            if [t.from, t.via, t.to].iter().any(|m| m.index() >= n) {
                return Err(NetworkError::UnknownTurn {
                    turn: format!("{} → {} → {}", t.from, t.via, t.to),
                    problem: "an intersection id is out of range".into(),
                });
            }
            let a = self
                .link_between(t.from, t.via)
                .ok_or_else(|| unknown(t.from, t.via))?;
            let b = self
                .link_between(t.via, t.to)
                .ok_or_else(|| unknown(t.via, t.to))?;
            pairs.push((a, b));
        }
        pairs.sort_unstable();
        pairs.dedup();
        let l = self.num_links();
        let mut after = vec![Vec::new(); l];
        let mut before = vec![Vec::new(); l];
        for (i, link) in self.links.iter().enumerate() {
            let came = LinkId::from_index(i);
            for &next in self.outgoing(link.to) {
                if pairs.binary_search(&(came, next)).is_err() {
                    after[i].push(next);
                    before[next.index()].push(came);
                }
            }
        }
        self.turns = Some(Turns {
            after,
            before,
            banned: pairs,
        });
        self.check_turns_connect()?;
        Ok(self)
    }

    /// Every link has a turn out, and reaches every link and is reached from every link.
    fn check_turns_connect(&self) -> Result<(), NetworkError> {
        let Some(t) = &self.turns else {
            return Ok(());
        };
        if let Some(i) = t.after.iter().position(|a| a.is_empty()) {
            return Err(NetworkError::TurnDeadEnd(
                self.link_name(LinkId::from_index(i)),
            ));
        }
        for forward in [true, false] {
            let next = if forward { &t.after } else { &t.before };
            let mut reached = vec![false; self.num_links()];
            let mut stack = vec![0usize];
            reached[0] = true;
            while let Some(l) = stack.pop() {
                for &n in &next[l] {
                    if !std::mem::replace(&mut reached[n.index()], true) {
                        stack.push(n.index());
                    }
                }
            }
            if let Some(i) = reached.iter().position(|r| !r) {
                let (first, other) = (self.link_name(LinkId(0)), self.link_name(LinkId(i as u32)));
                let (a, b) = if forward {
                    (first, other)
                } else {
                    (other, first)
                };
                return Err(NetworkError::TurnsStrand { from: a, to: b });
            }
        }
        Ok(())
    }

    /// Whether some turn is banned (then routers plan over links, see
    /// [`crate::model::routing`]).
    #[inline]
    pub fn has_turn_restrictions(&self) -> bool {
        self.turns.is_some()
    }

    /// The links a vehicle at `at` may leave by: every outgoing link if it stands there
    /// (`came` None, its origin), else those its turns out of `came` allow. `came` must end
    /// at `at`.
    #[inline]
    pub fn next_links(&self, at: IntersectionId, came: Option<LinkId>) -> &[LinkId] {
        match (&self.turns, came) {
            (Some(t), Some(c)) => {
                debug_assert_eq!(self.link(c).to, at, "came by a link into `at`");
                &t.after[c.index()]
            }
            _ => self.outgoing(at),
        }
    }

    /// Whether a vehicle arriving on `came` may leave on `next` (`next` must leave where
    /// `came` ends; false otherwise).
    #[inline]
    pub fn turn_allowed(&self, came: LinkId, next: LinkId) -> bool {
        self.link(came).to == self.link(next).from
            && self
                .turns
                .as_ref()
                .is_none_or(|t| t.banned.binary_search(&(came, next)).is_err())
    }

    /// The links whose vehicles may continue on `l` (a reverse Dijkstra's predecessors):
    /// every link into `l`'s start on a network without banned turns.
    #[inline]
    pub fn turns_into(&self, l: LinkId) -> &[LinkId] {
        match &self.turns {
            Some(t) => &t.before[l.index()],
            None => self.incoming(self.link(l).from),
        }
    }

    /// The outgoing link of `at` heading `d` (the compass table's, [`Network::outgoing_in`]) if
    /// a vehicle that came by `came` may take it.
    #[inline]
    pub fn outgoing_allowed(
        &self,
        at: IntersectionId,
        d: crate::model::ids::Direction,
        came: Option<LinkId>,
    ) -> Option<LinkId> {
        self.outgoing_in(at, d)
            .filter(|&l| came.is_none_or(|c| self.turn_allowed(c, l)))
    }

    /// The banned turns, as (arriving, leaving) link pairs in link order.
    pub fn banned_turns(&self) -> &[(LinkId, LinkId)] {
        self.turns.as_ref().map_or(&[], |t| &t.banned)
    }
}
