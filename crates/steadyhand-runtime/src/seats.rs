//! Who sits where in a VE: the peer seated as each user, the peers bound to one user, the
//! peers whose seat went to another while they were silent, and the refusals waiting to go
//! out. The rules that decide a seat are the [`EnvironmentNode`]'s (its module docs, "Seats");
//! this table only keeps their state.
//!
//! [`EnvironmentNode`]: crate::EnvironmentNode

use std::collections::VecDeque;
use std::time::Duration;

use steadyhand_transport::{ANY_USER, Body, Packet, Refusal};

use crate::node::PeerId;
use crate::session::HELLO_INTERVAL;

/// Refusals (and evicted peers) kept at most: a flood of Hellos loses the oldest.
const QUEUE: usize = 16;

/// A peer whose seat was given to another while it was silent.
#[derive(Debug, Clone, Copy)]
struct Evicted {
    peer: PeerId,
    /// The session it had, and the user it was.
    session_id: u64,
    user: u16,
    /// When it was last told.
    told: Option<Duration>,
}

/// The seat table of a VE of `users` users; see the module docs.
#[derive(Debug)]
pub(crate) struct Seats {
    holders: Vec<Option<PeerId>>,
    /// When each seat was last given (a peer that never sends a sample frees it after the
    /// silence timeout too).
    given_at: Vec<Duration>,
    /// Peers that may only ever be one user (the one peer of a single-peer link, user i's
    /// iceoryx2 service).
    bound: Vec<(PeerId, usize)>,
    evicted: VecDeque<Evicted>,
    refusals: VecDeque<(PeerId, Packet)>,
    unseated_dropped: u64,
}

impl Seats {
    /// `users` free seats.
    pub(crate) fn new(users: usize) -> Self {
        Self {
            holders: vec![None; users],
            given_at: vec![Duration::ZERO; users],
            bound: Vec::new(),
            evicted: VecDeque::with_capacity(QUEUE),
            refusals: VecDeque::with_capacity(QUEUE),
            unseated_dropped: 0,
        }
    }

    /// The peer seated as `user`.
    pub(crate) fn holder(&self, user: usize) -> Option<PeerId> {
        self.holders.get(user).copied().flatten()
    }

    /// The user `peer` is seated as.
    pub(crate) fn seat_of(&self, peer: PeerId) -> Option<usize> {
        self.holders.iter().position(|h| *h == Some(peer))
    }

    /// The user `peer` is bound to, if any.
    pub(crate) fn bound_user(&self, peer: PeerId) -> Option<usize> {
        self.bound.iter().find(|(p, _)| *p == peer).map(|(_, u)| *u)
    }

    /// The peer bound to `user`, if any.
    pub(crate) fn bound_peer(&self, user: usize) -> Option<PeerId> {
        self.bound.iter().find(|(_, u)| *u == user).map(|(p, _)| *p)
    }

    /// Binds `peer` to `user` alone.
    pub(crate) fn bind(&mut self, peer: PeerId, user: usize) {
        self.bound.retain(|(p, u)| *p != peer && *u != user);
        self.bound.push((peer, user));
    }

    /// When seat `user` was last given.
    pub(crate) fn given_at(&self, user: usize) -> Duration {
        self.given_at[user]
    }

    /// Seats `peer` as `user` at `now`. `old` is the session of the peer seated there before,
    /// if the seat was taken from it: what that peer sends next is answered with a refusal.
    pub(crate) fn give(&mut self, user: usize, peer: PeerId, now: Duration, old: Option<u64>) {
        if let (Some(previous), Some(session_id)) = (self.holders[user], old)
            && previous != peer
        {
            if self.evicted.len() == QUEUE {
                self.evicted.pop_front();
            }
            self.evicted.retain(|e| e.peer != previous && e.peer != peer);
            let user = user as u16;
            self.evicted.push_back(Evicted { peer: previous, session_id, user, told: None });
        }
        self.evicted.retain(|e| e.peer != peer);
        self.holders[user] = Some(peer);
        self.given_at[user] = now;
    }

    /// Seat `user` is free again.
    pub(crate) fn release(&mut self, user: usize) {
        self.holders[user] = None;
    }

    /// The seat for `peer`'s Hello asking for `user` (or any, [`ANY_USER`]), where `free(i)`
    /// says whether seat i may be given; or why there is none.
    pub(crate) fn choose(
        &self,
        peer: PeerId,
        user: u16,
        free: impl Fn(usize) -> bool,
    ) -> Result<usize, Refusal> {
        let k = self.holders.len();
        let i = match (self.bound_user(peer), user) {
            (None, ANY_USER) => return (0..k).find(|&i| free(i)).ok_or(Refusal::Full),
            (Some(b), ANY_USER) => b,
            (Some(b), u) if usize::from(u) != b => {
                return Err(if usize::from(u) < k {
                    Refusal::OtherUser
                } else {
                    Refusal::NoSuchUser
                });
            }
            (_, u) => usize::from(u),
        };
        if i >= k {
            Err(Refusal::NoSuchUser)
        } else if free(i) {
            Ok(i)
        } else {
            Err(Refusal::Taken)
        }
    }

    /// Queues a Refused in `dof` DOF for `peer`'s session `session_id`, which asked for
    /// `user` of a VE of `users`.
    pub(crate) fn refuse(
        &mut self,
        peer: PeerId,
        dof: u8,
        session_id: u64,
        user: u16,
        reason: Refusal,
    ) {
        let users = self.holders.len() as u16;
        let refused = Body::Refused { session_id, user, users, reason };
        let packet = Packet { dof, sequence: 0, sent_ns: 0, echo_ns: 0, body: refused };
        if self.refusals.len() == QUEUE {
            self.refusals.pop_front();
        }
        self.refusals.push_back((peer, packet));
    }

    /// An unseated `peer` sent something that is not a Hello at `now`: dropped, and, if its
    /// seat was given to another while it was silent, it is told so in `dof` DOF (at most
    /// once per Hello interval, so a peer streaming samples gets a refusal, not a flood).
    pub(crate) fn drop_unseated(&mut self, now: Duration, peer: PeerId, dof: u8) {
        self.unseated_dropped += 1;
        let Some(i) = self.evicted.iter().position(|e| e.peer == peer) else { return };
        let e = self.evicted[i];
        if e.told.is_some_and(|t| now.saturating_sub(t) < HELLO_INTERVAL) {
            return;
        }
        self.evicted[i].told = Some(now);
        self.refuse(peer, dof, e.session_id, e.user, Refusal::Taken);
    }

    /// Counts a datagram of an unseated peer dropped for another reason.
    pub(crate) fn count_unseated(&mut self) {
        self.unseated_dropped += 1;
    }

    /// The next refusal to send, and its peer.
    pub(crate) fn pop_refusal(&mut self) -> Option<(PeerId, Packet)> {
        self.refusals.pop_front()
    }

    /// Datagrams of unseated peers dropped.
    pub(crate) fn unseated_dropped(&self) -> u64 {
        self.unseated_dropped
    }
}
