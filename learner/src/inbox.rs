//! The learner's side of validation: decode, count rejections, track membership, and drop
//! fragments of other learner epochs. Which policy versions count is the training loop's one
//! lag check (`train`), which knows the round's window exactly.
//!
//! Every rejection is logged once per reason and peer kind at `warn` (a misconfigured actor
//! would otherwise flood the log) and counted; nothing received can make the learner panic.

use std::collections::{BTreeSet, HashMap};
use std::time::Instant;

use protocol::transport::Received;
use protocol::{Control, FragmentView, Message, RejectCounts, RejectReason};

use crate::membership::{Membership, MembershipEvent};

/// A message the learner should act on.
// A fragment view is a few slices and its shape, returned once per message: boxing it would
// allocate per fragment to save a copy of some 300 bytes.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Accepted<'a> {
    /// A fragment of this learner's epoch (the training loop decides whether its policy
    /// version is in the round's window).
    Fragment(FragmentView<'a>),
    /// A control message (join, heartbeat, leave).
    Control(Control),
}

/// Counters of what the inbox dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InboxCounts {
    /// Messages that failed validation, by reason.
    pub rejected: RejectCounts,
    /// Valid fragments from another learner epoch (collected before a learner restart).
    pub other_epoch: u64,
    /// Weights or shutdowns sent to the learner (only learners send those).
    pub misdirected: u64,
    /// Valid fragments from a process that is not a member (refused, or its id taken over).
    pub not_member: u64,
    /// The fragments taken from each actor process against its own count of those it sent.
    pub reconciled: Reconciliation,
}

/// What the learner took from the actor processes of its epoch against what they say they
/// sent (each heartbeat reports the fragments of the learner's epoch the process has sent so
/// far; messages of one actor arrive in order, so when its heartbeat arrives every fragment it
/// counted has arrived or been lost). Summed over processes, each at its last heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reconciliation {
    /// Actor processes that reported a count to this learner epoch.
    pub processes: u64,
    /// Fragments they reported sent.
    pub sent: u64,
    /// Fragments the learner had taken from them when they reported.
    pub received: u64,
    /// Fragments taken beyond those reported: counted twice or not sent (must be 0).
    pub surplus: u64,
    /// Fragments reported beyond those taken: lost on the way or not taken (not a member).
    pub missing: u64,
}

/// One actor process's fragments: taken by the learner, and (at its last heartbeat) reported
/// sent, with how many were taken then.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    taken: u64,
    reported: Option<(u64, u64)>,
}

/// Decodes, validates and filters what the learner receives.
#[derive(Debug)]
pub struct Inbox {
    config_hash: u64,
    learner_epoch: u64,
    membership: Membership,
    counts: InboxCounts,
    warned: BTreeSet<RejectReason>,
    /// By (actor id, nonce): one actor process.
    tallies: HashMap<(u32, u64), Tally>,
}

impl Inbox {
    /// An inbox for a learner of `learner_epoch` running the config with `config_hash`;
    /// `membership` decides liveness.
    pub fn new(config_hash: u64, learner_epoch: u64, membership: Membership) -> Self {
        Self {
            config_hash,
            learner_epoch,
            membership,
            counts: InboxCounts::default(),
            warned: BTreeSet::new(),
            tallies: HashMap::new(),
        }
    }

    /// Validates `received`; returns what to act on, or `None` (counted and, the first time
    /// per reason, logged) for anything dropped. `events` receives membership changes.
    pub fn accept<'a, R: Received>(
        &mut self,
        received: &'a R,
        now: Instant,
        events: &mut Vec<MembershipEvent>,
    ) -> Option<Accepted<'a>> {
        let message = match received.decode(self.config_hash) {
            Ok(m) => m,
            Err(e) => {
                self.counts.rejected.record(&e);
                let reason = e.reason();
                if self.warned.insert(reason) {
                    tracing::warn!(%reason, error = %e, "rejected a message (further ones of this kind are only counted)");
                }
                return None;
            }
        };
        match message {
            Message::Fragment(view) => {
                if view.info.learner_epoch != self.learner_epoch {
                    self.counts.other_epoch += 1;
                    return None;
                }
                let (member, event) =
                    self.membership
                        .on_fragment(view.info.actor_id, view.info.nonce, now);
                events.extend(event);
                if !member {
                    self.counts.not_member += 1;
                    return None;
                }
                let key = (view.info.actor_id, view.info.nonce);
                self.tallies.entry(key).or_default().taken += 1;
                Some(Accepted::Fragment(view))
            }
            Message::Control(control) => {
                if matches!(control, Control::Shutdown { .. } | Control::Refused { .. }) {
                    self.counts.misdirected += 1;
                    return None;
                }
                events.extend(self.membership.on_control(&control, now));
                if let Control::Heartbeat {
                    actor_id,
                    nonce,
                    learner_epoch,
                    fragments_sent,
                    ..
                } = control
                {
                    if learner_epoch == self.learner_epoch {
                        let tally = self.tallies.entry((actor_id, nonce)).or_default();
                        tally.reported = Some((fragments_sent, tally.taken));
                    }
                }
                Some(Accepted::Control(control))
            }
            Message::Weights(_) => {
                self.counts.misdirected += 1;
                None
            }
        }
    }

    /// Declares silent actors lost (call on the periodic tick).
    pub fn check_timeouts(&mut self, now: Instant) -> Vec<MembershipEvent> {
        self.membership.check_timeouts(now)
    }

    /// The membership.
    pub fn membership(&self) -> &Membership {
        &self.membership
    }

    /// What was dropped so far, and the reconciliation with the actors' counts.
    pub fn counts(&self) -> InboxCounts {
        let mut reconciled = Reconciliation::default();
        for &(sent, taken) in self.tallies.values().filter_map(|t| t.reported.as_ref()) {
            reconciled.processes += 1;
            reconciled.sent += sent;
            reconciled.received += taken;
            reconciled.surplus += taken.saturating_sub(sent);
            reconciled.missing += sent.saturating_sub(taken);
        }
        InboxCounts {
            reconciled,
            ..self.counts
        }
    }
}
