//! Fuzz target `endpoint`: an [`Endpoint`] (link + decode + newest-wins + control queue) over
//! an in-process link, fed the datagram sequence of an op stream (`steadyhand_fuzz` docs):
//! raw, CRC-repaired and built frames are sent into the link's far end; a Tick or Wait op
//! polls (`poll`, `poll_timeout(0)`), a Control or Close op drains the control queue.
//!
//! The endpoint has no clock (time matters to the nodes, fuzzed by the node targets), so the
//! ops' time steps only order the polls. Asserts, after every poll:
//! - what it hands up is a state packet of its dof with finite values, newer (higher
//!   sequence) than the last one handed up of its kind in the same peer session;
//! - the held samples (`latest_device_state`, `latest_environment_force`) are finite;
//! - queued control packets are control packets of its dof with a finite rate;
//! - every frame sent was received, and each was counted exactly once: as a decode error,
//!   a newest-wins verdict or a control packet.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use steadyhand_fuzz::{Input, Op, Ops, packet_is_finite, repair_crc};
use steadyhand_transport::{
    Endpoint, InProcessLink, Link, MAX_FRAME_LEN, PacketKind, encode_to_vec,
};

/// Frames the in-process link buffers.
const LINK_CAPACITY: usize = 64;

/// Checks of one target run.
struct Run {
    endpoint: Endpoint,
    far: InProcessLink,
    dof: u8,
    sent: u64,
    /// Sequence of the last DeviceState / EnvironmentForce handed up, in this peer session.
    last: [Option<u64>; 2],
    resets: u64,
}

impl Run {
    fn send(&mut self, frame: &[u8]) {
        let frame = &frame[..frame.len().min(MAX_FRAME_LEN)];
        if self.far.send(frame).is_err() {
            // The link's queue is full: the endpoint drains it, then the frame fits.
            self.poll(false);
            self.far.send(frame).expect("a drained link takes a frame");
        }
        self.sent += 1;
    }

    fn poll(&mut self, timeout: bool) {
        let got =
            if timeout { self.endpoint.poll_timeout(Duration::ZERO) } else { self.endpoint.poll() };
        let got = got.expect("an in-process link whose far end lives does not fail");
        let stats = self.endpoint.stats();
        if stats.session_resets != self.resets {
            self.resets = stats.session_resets;
            self.last = [None, None];
        }
        if let Some(p) = got {
            assert!(p.kind().is_state(), "poll handed up a control packet: {p:?}");
            assert_eq!(p.dof, self.dof);
            assert!(packet_is_finite(&p), "non-finite state handed up: {p:?}");
            let k = usize::from(p.kind() == PacketKind::EnvironmentForce);
            if let Some(last) = self.last[k] {
                assert!(p.sequence > last, "{p:?} handed up after sequence {last}");
            }
            self.last[k] = Some(p.sequence);
        }
        if let Some(s) = self.endpoint.latest_device_state::<6>().get() {
            assert!(s.x.iter().chain(s.v.iter()).all(|c| c.is_finite()) && s.energy.is_finite());
        }
        if let Some(f) = self.endpoint.latest_environment_force::<6>().get() {
            assert!(f.f.iter().all(|c| c.is_finite()) && f.energy.is_finite());
        }
        // Everything sent was drained (MAX_DRAIN > the link's capacity) and counted once.
        assert_eq!(stats.frames_received, self.sent);
        let s = stats.state;
        let counted = stats.decode_errors.total()
            + s.accepted
            + s.stale
            + s.duplicate
            + s.too_far
            + stats.control_received;
        assert_eq!(counted, stats.frames_received, "{stats:?}");
    }

    fn drain_control(&mut self) {
        while let Some(p) = self.endpoint.pop_control() {
            assert!(!p.kind().is_state(), "a state packet in the control queue: {p:?}");
            assert_eq!(p.dof, self.dof);
            assert!(packet_is_finite(&p), "non-finite control packet: {p:?}");
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let mut input = Input::new(data);
    let dof = input.u8() % 6 + 1;
    // A small queue: cheap to allocate per input, and a full one exercises the drain.
    let (near, far) = InProcessLink::pair_with_capacity(LINK_CAPACITY);
    let endpoint = Endpoint::new(Box::new(near), dof).expect("a valid dof");
    let mut run = Run { endpoint, far, dof, sent: 0, last: [None, None], resets: 0 };
    for op in Ops::new(input, dof) {
        match op {
            Op::Tick(_) => run.poll(false),
            Op::Wait(_) => run.poll(true),
            Op::Raw { bytes, .. } => run.send(bytes),
            Op::Repaired { bytes, .. } => {
                let mut frame = bytes.to_vec();
                repair_crc(&mut frame);
                run.send(&frame);
            }
            // A packet that cannot be encoded cannot be on a link either.
            Op::Packet { packet, .. } | Op::Decoded { packet, .. } => {
                if let Ok(frame) = encode_to_vec(&packet) {
                    run.send(&frame);
                }
            }
            Op::Control(_) | Op::Close => run.drain_control(),
        }
    }
    run.poll(false);
    run.drain_control();
});
