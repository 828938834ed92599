//! Whole sessions of the sans-IO nodes on a manual clock: a device node and a VE node joined
//! by a deterministic wire that delivers each frame a whole number of ticks later. No sockets
//! and no threads, so what the two-process tests can only bound is checked exactly here.

mod common;

use std::time::Duration;

use common::{Wire, ms};

use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, DeviceTick, EnvironmentNode, EnvironmentNodeConfig,
    EnvironmentTick, SimulatedDevice, WatchdogConfig,
};
use steadyhand::{CompensatorKind, Scenario, VirtualEnvironment, simulate};

const MAX_FORCE: f64 = 20.0;

fn device(s: &Scenario, watchdog: WatchdogConfig) -> DeviceNode<1, SimulatedDevice<1>> {
    let dev = SimulatedDevice::<1>::new(s, DeviceSpec::new(MAX_FORCE)).unwrap();
    let config = DeviceNodeConfig { session_id: 1, watchdog, ..DeviceNodeConfig::from_scenario(s) };
    DeviceNode::new(dev, config).unwrap()
}

fn ve(s: &Scenario, session_id: u64) -> EnvironmentNode<1> {
    let world = VirtualEnvironment::new(&s.environment, s.dt).unwrap();
    let config =
        EnvironmentNodeConfig { session_id, ..EnvironmentNodeConfig::from_scenario(s).unwrap() };
    EnvironmentNode::new(world, config).unwrap()
}

/// Device and VE over a wire with `d1` / `d2` ticks of delay; `ve_at(k)` says which VE
/// (by session id) runs at tick k, if any (a VE that stops loses what was in flight to it).
struct Session {
    device: DeviceNode<1, SimulatedDevice<1>>,
    ve: Option<(u64, EnvironmentNode<1>)>,
    forward: Wire,
    backward: Wire,
    d1: u64,
    d2: u64,
    /// Whether a VE that stops says Bye first (a graceful restart) instead of vanishing.
    graceful: bool,
}

impl Session {
    fn new(s: &Scenario, d1: u64, d2: u64, watchdog: WatchdogConfig) -> Self {
        Self {
            device: device(s, watchdog),
            ve: None,
            forward: Wire::default(),
            backward: Wire::default(),
            d1,
            d2,
            graceful: false,
        }
    }

    fn tick(
        &mut self,
        s: &Scenario,
        k: u64,
        ve_id: Option<u64>,
    ) -> (DeviceTick<1>, Option<EnvironmentTick<1>>) {
        for frame in self.backward.due(k) {
            self.device.handle_datagram(ms(k), &frame).unwrap();
        }
        let dev = self.device.tick(ms(k)).unwrap();
        while let Some(p) = self.device.poll_transmit() {
            self.forward.send(k + self.d1, &p);
        }
        if self.ve.as_ref().map(|(id, _)| *id) != ve_id {
            if let (true, Some((_, old))) = (self.graceful, self.ve.as_mut()) {
                old.close(ms(k));
                while let Some((_, p)) = old.poll_transmit() {
                    self.backward.send(k + self.d2, &p);
                }
            }
            self.ve = ve_id.map(|id| (id, ve(s, id)));
        }
        let arrived = self.forward.due(k);
        let Some((_, node)) = self.ve.as_mut() else { return (dev, None) };
        for frame in arrived {
            node.handle_user_datagram(ms(k), 0, &frame).unwrap();
        }
        let env = node.tick(ms(k)).unwrap()[0];
        while let Some((_, p)) = node.poll_transmit() {
            self.backward.send(k + self.d2, &p);
        }
        (dev, Some(env))
    }
}

#[test]
fn a_fig4_session_of_the_nodes_is_the_simulation_exactly() {
    // The nodes run the simulator's halves in the simulator's order; with the delays as
    // whole ticks, one sample per tick and no watchdog ramp, every signal matches.
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = 8.0;
    let trace = simulate(&s, CompensatorKind::Mmsp).unwrap();
    let no_ramp = WatchdogConfig { timeout: Duration::from_secs(10), ramp: Duration::ZERO };
    let mut session = Session::new(&s, 1000, 500, no_ramp);
    let (mut worst_x_h, mut worst_f_e, mut active) = (0.0f64, 0.0f64, 0);
    for k in 0..s.steps() as u64 {
        let (dev, env) = session.tick(&s, k, Some(7));
        let i = k as usize;
        worst_x_h = worst_x_h.max((dev.x_h[0] - trace.x_h[i]).abs());
        assert!((dev.x_m[0] - trace.x_m[i]).abs() < 1e-9, "x_m at tick {k}");
        assert!((dev.f_e_recv[0] - trace.f_e_recv[i]).abs() < 1e-9, "α F_e(t − τ2) at tick {k}");
        if let Some(env) = env.filter(|e| e.active) {
            active += 1;
            worst_f_e = worst_f_e.max((env.f_e[0] - trace.f_e[i]).abs());
            assert!((env.x_e[0] - trace.x_e[i]).abs() < 1e-9, "x_e at tick {k}");
        }
    }
    assert!(worst_x_h < 1e-12, "x_h differs by {worst_x_h}");
    assert!(worst_f_e < 1e-9, "F_e differs by {worst_f_e}");
    assert_eq!(active, s.steps() - 1000, "the VE is active from the first sample on");
    assert!(trace.f_e.iter().any(|f| *f > 1.0), "the session really touched the wall");
}

/// Peaks of a fig4 session with 50 ms each way in which the VE with session id 7 dies at
/// `kill` (what was in flight to it is lost) and a new VE process (id 8) starts at `restart`
/// (with `restart` ≤ `kill` the first VE runs on: the same session without a restart).
struct RestartRun {
    /// Ticks at the device's force clamp.
    clamped: usize,
    /// Largest ‖F_h‖.
    peak_f_h: f64,
    /// Largest ‖F_e‖ of the VE running from `restart` on: in its first second, and overall.
    peak_resumed: f64,
    peak_after: f64,
    /// Ticks of the first VE in contact (F_e > 0.5 N).
    contact_before: usize,
    /// VE joins the device saw.
    joins: u64,
    /// The probe position x_e of whichever VE runs, per tick (NaN while none does).
    x_e: Vec<f64>,
}

fn restart_run(kill: u64, restart: u64) -> RestartRun {
    restart_run_with(kill, restart, false)
}

/// [`restart_run`], the first VE saying Bye before it stops if `graceful`.
fn restart_run_with(kill: u64, restart: u64, graceful: bool) -> RestartRun {
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = 14.0;
    let mut session = Session::new(&s, 50, 50, WatchdogConfig::default());
    session.graceful = graceful;
    let mut run = RestartRun {
        clamped: 0,
        peak_f_h: 0.0,
        peak_resumed: 0.0,
        peak_after: 0.0,
        contact_before: 0,
        joins: 0,
        x_e: Vec::new(),
    };
    for k in 0..s.steps() as u64 {
        let ve_id = if k < kill {
            Some(7)
        } else if k < restart {
            None
        } else {
            Some(8)
        };
        let (dev, env) = session.tick(&s, k, ve_id);
        run.peak_f_h = run.peak_f_h.max(dev.f_h.unwrap().norm());
        if dev.force.norm() >= MAX_FORCE - 1e-9 {
            run.clamped += 1;
        }
        let Some(env) = env else {
            run.x_e.push(f64::NAN);
            continue;
        };
        run.x_e.push(env.x_e[0]);
        if k < kill.min(restart) && env.f_e[0] > 0.5 {
            run.contact_before += 1;
        }
        if k >= restart {
            run.peak_after = run.peak_after.max(env.f_e.norm());
            if k < restart + 1000 {
                run.peak_resumed = run.peak_resumed.max(env.f_e.norm());
            }
        }
    }
    run.joins = session.device.stats().peer_joins;
    run
}

#[test]
fn a_ve_restarted_during_contact_brings_the_force_back_smoothly() {
    // The operator pushes hardest at 5 s (F_h = 0.5 + sin(π t / 2) N); the VE dies at 4.5 s
    // and a new one starts at 4.8 s, while the device presses on the wall.
    let restarted = restart_run(4500, 4800);
    // The same session without a restart, for what the scenario itself produces from 4.8 s.
    let steady = restart_run(u64::MAX, 4800);
    assert!(restarted.contact_before > 1000, "the VE was restarted during contact");
    assert_eq!(restarted.joins, 2, "the device saw the new VE join");
    assert_eq!(restarted.clamped, 0, "no tick at the force clamp");
    assert!(
        restarted.peak_resumed <= 2.0 * restarted.peak_f_h,
        "the new VE's first second peaks at {} N, more than twice the operator's {} N",
        restarted.peak_resumed,
        restarted.peak_f_h
    );
    assert!(restarted.peak_resumed > 0.5, "and the wall is felt again");
    assert!(
        restarted.peak_after <= 1.05 * steady.peak_after,
        "after the restart F_e peaks at {} N; without one, at {} N",
        restarted.peak_after,
        steady.peak_after
    );
}

#[test]
fn a_ve_restarted_in_free_space_after_contact_keeps_the_world_where_it_was() {
    // The operator pulls back from the wall between 2.3 s and 3.7 s; the VE dies at 2.9 s,
    // after more than a second of contact, and a new one starts at 3.1 s. The device's model
    // x_c carries that contact's history; the new VE must not inherit it as an offset: its
    // probe follows the device just as the uninterrupted VE's does.
    let restarted = restart_run(2900, 3100);
    let steady = restart_run(u64::MAX, 3100);
    assert!(restarted.contact_before > 1000, "there was contact before the restart");
    assert_eq!(restarted.clamped, 0);
    let worst =
        (3400..3700).map(|k| (restarted.x_e[k] - steady.x_e[k]).abs()).fold(0.0f64, f64::max);
    assert!(worst < 0.005, "the new VE's probe is {worst} m from where the old one would be");
}

#[test]
fn a_ve_that_says_bye_and_is_replaced_during_contact_brings_the_force_back_smoothly() {
    // The same as a crash, but the old VE ends its session with Bye: the device then knows it
    // has no VE, greets the next one itself, and must not carry the old session's x_c into it.
    let restarted = restart_run_with(4500, 4800, true);
    let steady = restart_run(u64::MAX, 4800);
    assert_eq!(restarted.joins, 2);
    assert_eq!(restarted.clamped, 0, "no tick at the force clamp");
    assert!(
        restarted.peak_resumed <= 2.0 * restarted.peak_f_h,
        "first second after the restart peaks at {} N",
        restarted.peak_resumed
    );
    assert!(restarted.peak_after <= 1.05 * steady.peak_after);
    let worst =
        (5400..5600).map(|k| (restarted.x_e[k] - steady.x_e[k]).abs()).fold(0.0f64, f64::max);
    assert!(worst < 0.01, "the new VE's probe is {worst} m off");
}

/// Everything `poll` hands out, encoded as it would go on the wire.
fn frames(mut poll: impl FnMut() -> Option<steadyhand::transport::Packet>) -> Vec<Vec<u8>> {
    std::iter::from_fn(|| poll().map(|p| steadyhand::transport::encode_to_vec(&p).unwrap()))
        .collect()
}

#[test]
fn the_device_knows_when_the_last_frame_it_took_answered_its_newest_state() {
    // `answered` is what a lock-step driver waits for, and what lets its host skip the read
    // before the next tick: only a force that echoes the newest state's timestamp, taken in
    // last, with no tick since.
    let s = Scenario::preset("fig4").unwrap();
    let mut dev = device(&s, WatchdogConfig::default());
    let mut env = ve(&s, 2);
    let mut k = 0;
    while !(dev.peer_known() && env.peer_known(0)) {
        assert!(k < 50, "no handshake in 50 ticks");
        dev.tick(ms(k)).unwrap();
        for f in frames(|| dev.poll_transmit()) {
            env.handle_user_datagram(ms(k), 0, &f).unwrap();
        }
        env.tick(ms(k)).unwrap();
        for f in frames(|| env.poll_transmit().map(|(_, p)| p)) {
            dev.handle_datagram(ms(k), &f).unwrap();
        }
        k += 1;
    }
    // State k goes out; the VE ticks once before it arrives (a force echoing state k-1) and
    // once after (the answer).
    dev.tick(ms(k)).unwrap();
    assert!(!dev.answered(), "nothing came since the tick");
    let state = frames(|| dev.poll_transmit());
    env.tick(ms(k)).unwrap();
    let before_it = frames(|| env.poll_transmit().map(|(_, p)| p));
    for f in &state {
        env.handle_user_datagram(ms(k), 0, f).unwrap();
    }
    env.tick(ms(k)).unwrap();
    let answer = frames(|| env.poll_transmit().map(|(_, p)| p));
    assert_eq!((before_it.len(), answer.len()), (1, 1));

    dev.handle_datagram(ms(k), &before_it[0]).unwrap();
    assert!(!dev.answered(), "a force computed before the VE had state {k}");
    dev.handle_datagram(ms(k), &answer[0]).unwrap();
    assert!(dev.answered(), "the answer to state {k}");
    dev.handle_datagram(ms(k), &answer[0]).unwrap();
    assert!(!dev.answered(), "a duplicate of it is dropped (newest wins): not an answer");
    dev.handle_datagram(ms(k), &answer[0][..10]).unwrap();
    assert!(!dev.answered(), "a truncated frame is none");
    let ticks_answered = dev.stats().ticks_answered;
    dev.tick(ms(k + 1)).unwrap();
    assert!(!dev.answered(), "a tick sends a newer state");
    // That tick began with state k's answer taken (the frames after it do not undo that).
    assert_eq!(dev.stats().ticks_answered, ticks_answered + 1);

    // Two ticks at the same instant: an echo of their timestamp does not say which it answers.
    let forces = dev.stats().forces_received;
    dev.tick(ms(k + 1)).unwrap();
    let states = frames(|| dev.poll_transmit());
    assert_eq!(states.len(), 2);
    for f in &states {
        env.handle_user_datagram(ms(k + 1), 0, f).unwrap();
    }
    env.tick(ms(k + 1)).unwrap();
    for f in frames(|| env.poll_transmit().map(|(_, p)| p)) {
        dev.handle_datagram(ms(k + 1), &f).unwrap();
    }
    assert_eq!(dev.stats().forces_received, forces + 1, "the force was taken in");
    assert!(!dev.answered(), "the same stamp twice");
    // The state of tick k + 1 had no answer before the second tick, nor did that one's.
    dev.tick(ms(k + 2)).unwrap();
    assert_eq!(dev.stats().ticks_answered, ticks_answered + 1, "no tick began answered since");
}
