//! Per-step costs: each compensator half (every [`CompensatorKind::ALL`], so kinds added later
//! are measured too), the VE, the plant, packet encode/decode, the network emulator, one
//! recorder `try_record`, and the whole work of both nodes on their hosts for one round trip
//! (beside the same link operations alone).
//!
//! `cargo bench --bench step`. See docs/BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use steadyhand::record::{DeviceRecord, DofVec, Record, Recorder, RecorderConfig, SessionInfo};
use steadyhand::runtime::{
    DeviceNode, DeviceNodeConfig, DeviceSpec, EnvironmentNode, EnvironmentNodeConfig, LinkSpec,
    LocalHost, SimulatedDevice,
};
use steadyhand::transport::{
    Body, DeviceState, Emulated, EmulatorConfig, InProcessLink, Link, ManualClock, Packet, decode,
    encode,
};
use steadyhand::{
    BackwardSample, CompensatorKind, DelayProfile, ForwardSample, MassDamper, Scenario, Vector,
    VirtualEnvironment,
};

fn fig4() -> Scenario {
    Scenario::preset("fig4").expect("preset")
}

fn compensator_halves(c: &mut Criterion) {
    let s = fig4();
    let params = s.compensator_params();
    let mut g = c.benchmark_group("compensator_1dof");
    for kind in CompensatorKind::ALL {
        let mut device = kind.device_half::<1>(&params, s.dt).expect("device half");
        let mut k = 0u64;
        g.bench_function(format!("{}/device_half", kind.name()), |b| {
            b.iter(|| {
                k += 1;
                let phase = (k % 1000) as f64 * 1e-3;
                let x = Vector::<1>::new(0.2 * phase);
                let v = Vector::<1>::new(0.1);
                let back = BackwardSample { f: Vector::<1>::new(phase), energy: 0.0 };
                black_box(device.step(
                    black_box(&x),
                    black_box(&v),
                    black_box(&steadyhand::Latest::of(back)),
                ))
            })
        });
        let mut env = kind.environment_half::<1>(&params, s.dt).expect("VE half");
        g.bench_function(format!("{}/environment_half", kind.name()), |b| {
            b.iter(|| {
                k += 1;
                let phase = (k % 1000) as f64 * 1e-3;
                let fwd = ForwardSample {
                    x: Vector::<1>::new(phase),
                    v: Vector::<1>::new(0.1),
                    energy: 0.0,
                    hand: None,
                };
                let r = env.reference(black_box(&steadyhand::Latest::of(fwd)));
                black_box(env.feedback(black_box(&Vector::<1>::new(phase))));
                black_box(r)
            })
        });
    }
    g.finish();
}

fn ve_and_plant(c: &mut Criterion) {
    let s = fig4();
    let mut g = c.benchmark_group("physics_1dof");
    let mut ve = VirtualEnvironment::<1>::new(&s.environment, s.dt).expect("VE");
    let mut k = 0u64;
    // A reference sweeping into and out of the wall, so contact and free space both count.
    g.bench_function("ve_step", |b| {
        b.iter(|| {
            k += 1;
            let x = 0.1 + 0.15 * ((k % 2000) as f64 / 1000.0 - 1.0).abs();
            black_box(ve.step(black_box(&Vector::<1>::new(x)), black_box(&Vector::<1>::new(0.05))))
        })
    });
    let mut plant = MassDamper::<1>::new(s.device, s.dt).expect("plant");
    g.bench_function("plant_step", |b| {
        b.iter(|| {
            plant.step(black_box(&Vector::<1>::new(0.5)));
            black_box(plant.x)
        })
    });
    g.finish();
}

fn packet(sequence: u64) -> Packet {
    let mut state = DeviceState::default();
    state.x[0] = 0.123;
    state.v[0] = -0.5;
    Packet {
        dof: 1,
        sequence,
        sent_ns: sequence * 1_000_000,
        echo_ns: 7,
        body: Body::DeviceState(state),
    }
}

fn packets(c: &mut Criterion) {
    let mut g = c.benchmark_group("packet");
    let mut buf = [0u8; 256];
    let mut seq = 0u64;
    g.bench_function("encode_device_state_1dof", |b| {
        b.iter(|| {
            seq += 1;
            black_box(encode(black_box(&packet(seq)), &mut buf).expect("encode"))
        })
    });
    let n = encode(&packet(1), &mut buf).expect("encode");
    let frame = buf[..n].to_vec();
    g.bench_function("decode_device_state_1dof", |b| {
        b.iter(|| black_box(decode(black_box(&frame)).expect("decode")))
    });
    g.finish();
}

fn emulator(c: &mut Criterion) {
    let mut g = c.benchmark_group("emulator");
    // Constant 50-step delay: every send holds one frame and releases one.
    let config = EmulatorConfig {
        delay: DelayProfile::Constant { delay: 0.05 },
        ..EmulatorConfig::default()
    };
    let clock = ManualClock::new();
    let (a, mut b_end) = InProcessLink::pair_with_capacity(1 << 16);
    let mut link = Emulated::with_clock(a, config, clock.clone()).expect("emulator");
    let mut buf = [0u8; 256];
    let n = encode(&packet(1), &mut buf).expect("encode");
    let frame = buf[..n].to_vec();
    let mut rx = [0u8; 256];
    g.bench_function("send_and_release_1ms_tick", |b| {
        b.iter(|| {
            clock.advance(Duration::from_millis(1));
            link.send(black_box(&frame)).expect("send");
            while b_end.try_recv(&mut rx).expect("recv").is_some() {}
        })
    });
    g.finish();
}

fn recorder(c: &mut Criterion) {
    let mut g = c.benchmark_group("recorder");
    let s = fig4();
    let session =
        SessionInfo::live("device", &s, CompensatorKind::Mmsp, 1000.0, None).expect("session");
    let path = std::env::temp_dir().join(format!("steadyhand-bench-{}.mcap", std::process::id()));
    let rec = Recorder::create(&path, &session, RecorderConfig::default()).expect("recorder");
    let d = DofVec::new(&[0.1]);
    let record = Record::Device(DeviceRecord { t: 0.0, x_m: d, v_m: d, x_h: d, v_h: d });
    let mut t = 0u64;
    // The cost the loop pays per record (queued or dropped, never waiting for the writer).
    g.bench_function("try_record", |b| {
        b.iter(|| {
            t += 1;
            black_box(rec.try_record(t, black_box(record)))
        })
    });
    g.finish();
    drop(rec);
    let _ = std::fs::remove_file(&path);
}

/// Both nodes on their hosts in lock step on one thread, over an in-process link: the device's
/// host steps (right after the answer it took, so without reading its link first: docs/
/// ARCHITECTURE.md; ticks the fig4 device, the MMSP device half, the watchdog and the force
/// limiter, sends x_h), the VE's host steps (reads the DeviceState, ticks its node: checks,
/// newest wins, playout, MMSP VE half, one fig4 VE step; sends F_e, then finds its link
/// empty), and the device's host takes the answer. Beside it, the same link operations alone
/// (two sends, two frames read, one empty read): the difference is the CPU our stack adds to
/// every round trip, whatever the transport, and no wait is in either.
fn round_trip_work(c: &mut Criterion) {
    let mut g = c.benchmark_group("round_trip_work");
    let s = fig4();
    let (a, b) = InProcessLink::pair();
    let device = SimulatedDevice::<1>::new(&s, DeviceSpec::new(20.0)).expect("device");
    let config = DeviceNodeConfig { session_id: 1, ..DeviceNodeConfig::from_scenario(&s) };
    let node = DeviceNode::new(device, config).expect("device node");
    let mut dev = LocalHost::new_local(node, LinkSpec::custom(Box::new(a))).expect("device host");
    let world = VirtualEnvironment::<1>::new(&s.environment, s.dt).expect("VE");
    let config = EnvironmentNodeConfig {
        session_id: 2,
        ..EnvironmentNodeConfig::from_scenario(&s).unwrap()
    };
    let node = EnvironmentNode::new(world, config).expect("VE node");
    let mut ve = LocalHost::new_local(node, LinkSpec::custom(Box::new(b))).expect("VE host");
    // Whether the device took the answer to the state it sent (each host's node time its
    // own clock's, as a wait stamps what arrives with it).
    let mut exchange = || {
        dev.step(dev.elapsed()).expect("device step");
        ve.step(ve.elapsed()).expect("VE step");
        assert!(dev.wait_datagram(Duration::from_secs(1)).expect("receive"), "no answer");
        dev.node().answered()
    };
    // The handshake and the playout's start, so that every measured exchange is a session's.
    for _ in 0..200 {
        exchange();
    }
    g.bench_function("both_nodes_1dof", |b| b.iter(|| assert!(exchange(), "not the answer")));
    let (mut x, mut y) = InProcessLink::pair();
    let (state, force) = ([1u8; 64], [2u8; 56]);
    let mut buf = [0u8; 256];
    g.bench_function("link_alone", |b| {
        b.iter(|| {
            x.send(black_box(&state)).expect("send");
            assert!(y.try_recv(&mut buf).expect("recv").is_some());
            y.send(black_box(&force)).expect("send");
            assert!(y.try_recv(&mut buf).expect("recv").is_none());
            assert!(x.try_recv(&mut buf).expect("recv").is_some());
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = compensator_halves, ve_and_plant, packets, emulator, recorder, round_trip_work
}
criterion_main!(benches);
