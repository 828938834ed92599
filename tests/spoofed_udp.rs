//! The attacks of the hardening issue against a real, authenticated `serve` + `device` session
//! over UDP, with the forged datagrams sent from a raw socket under the peer's own source
//! address, so that source filtering cannot help and only the seal does. Everything runs in a
//! network namespace this test makes for itself (the test binary runs itself again inside
//! one: as root, as CI is, a new network namespace; otherwise a user namespace with one, where
//! the raw socket is allowed too), on its loopback only.
//!
//! The attacks, from 2.5 s into the 9 s session for about 3.5 s, at the device (from the VE's address) and
//! at the VE (from the device's): forged forces far ahead in sequence, one with the last
//! sequence number, Hellos of new sessions, device states, a 15 N force then 3000 of 10⁵ N,
//! 20 000 random frames with a valid checksum, forged sealed datagrams, and the session's own
//! sealed datagrams captured off the wire and played back. Pass means: nothing forged or
//! replayed is accepted (every one counted as unauthenticated or replayed), no force at the
//! clamp, the link never lost, one session each way, and the force the device felt is the
//! simulator's (the run without the attack) within the live tube. Then the captured session
//! is played to a fresh device with no VE: it connects to nothing and renders nothing. And
//! a flood from another address, as fast as one core sends it, while a session runs.

mod common;

use std::net::{Ipv4Addr, SocketAddrV4};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::{
    finish, forged_force, forged_frame, key_options, random_frames, read_csv, report, scratch,
    spawn, strings, tube_error,
};
use steadyhand::transport::{Body, DeviceState, MAX_DOF};
use steadyhand::{CompensatorKind, Scenario, simulate};

/// Set in the copy of this test that runs inside the namespace.
const INSIDE: &str = "STEADYHAND_TEST_IN_NETNS";
const VE: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 7700);
const DEVICE: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 7701);

/// Runs test `name` of this binary again in a network namespace of its own; true when this
/// is that copy. The outer copy asserts that the inner one passed (never a silent skip: if
/// no namespace can be made, the test fails and says why).
fn inside_own_namespace(name: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return true;
    }
    // One at a time: each runs two 1 kHz loops and an attacker (the flood, a core's worth)
    // on CI's two cores; side by side, the loops fell behind and the replays came after the
    // device had ended.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    use std::os::unix::process::CommandExt;
    // SAFETY: geteuid/getegid cannot fail.
    let (uid, gid) = unsafe { (libc::geteuid(), libc::getegid()) };
    // Prepared before the fork: nothing allocates between fork and exec.
    let maps = [
        ("/proc/self/setgroups\0", "deny".to_owned()),
        ("/proc/self/uid_map\0", format!("0 {uid} 1")),
        ("/proc/self/gid_map\0", format!("0 {gid} 1")),
    ];
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args([name, "--exact", "--nocapture", "--test-threads=1"]).env(INSIDE, "1");
    // SAFETY: unshare, open, write and close are async-signal-safe; the strings exist already.
    unsafe {
        cmd.pre_exec(move || {
            let flags = if uid == 0 {
                libc::CLONE_NEWNET
            } else {
                libc::CLONE_NEWUSER | libc::CLONE_NEWNET
            };
            if libc::unshare(flags) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if uid != 0 {
                // Root of the new user namespace, so the raw socket is allowed in it.
                for (path, text) in &maps {
                    let fd = libc::open(path.as_ptr().cast(), libc::O_WRONLY);
                    if fd < 0 || libc::write(fd, text.as_ptr().cast(), text.len()) < 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    libc::close(fd);
                }
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap_or_else(|e| {
        panic!("cannot make a network namespace for the raw-socket test ({e}): run as root")
    });
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "inside its namespace the test failed:\n{text}");
    assert!(text.contains("1 passed"), "the inner test did not run:\n{text}");
    false
}

/// Brings the namespace's loopback up (a new namespace starts with it down).
fn loopback_up() {
    // SAFETY: a plain socket and two ioctls on a zeroed, NUL-terminated ifreq.
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_DGRAM, 0);
        assert!(fd >= 0, "socket: {}", std::io::Error::last_os_error());
        let mut ifr: libc::ifreq = std::mem::zeroed();
        for (i, b) in b"lo".iter().enumerate() {
            ifr.ifr_name[i] = *b as libc::c_char;
        }
        assert_eq!(libc::ioctl(fd, libc::SIOCGIFFLAGS, &mut ifr), 0);
        ifr.ifr_ifru.ifru_flags |= libc::IFF_UP as libc::c_short;
        assert_eq!(libc::ioctl(fd, libc::SIOCSIFFLAGS, &ifr), 0, "cannot bring lo up");
        libc::close(fd);
    }
}

/// A raw IPv4 socket: sends UDP datagrams with any source address and port, and sees every
/// UDP datagram on the loopback (a copy; the real one still reaches its socket).
struct Raw(libc::c_int);

impl Raw {
    fn open() -> Self {
        // SAFETY: socket(2) and setsockopt(2) on values we own.
        unsafe {
            let fd = libc::socket(libc::AF_INET, libc::SOCK_RAW, libc::IPPROTO_UDP);
            assert!(fd >= 0, "raw socket: {}", std::io::Error::last_os_error());
            let on: libc::c_int = 1;
            let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
            let p = (&on as *const libc::c_int).cast();
            assert_eq!(libc::setsockopt(fd, libc::IPPROTO_IP, libc::IP_HDRINCL, p, len), 0);
            let timeout = libc::timeval { tv_sec: 0, tv_usec: 20_000 };
            let len = std::mem::size_of::<libc::timeval>() as libc::socklen_t;
            let p = (&timeout as *const libc::timeval).cast();
            assert_eq!(libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVTIMEO, p, len), 0);
            Raw(fd)
        }
    }

    /// Sends `payload` as a UDP datagram from `from` to `to`.
    fn send(&self, from: SocketAddrV4, to: SocketAddrV4, payload: &[u8]) {
        let len = 28 + payload.len();
        let mut p = vec![0u8; len];
        p[0] = 0x45; // IPv4, 20-byte header
        p[2..4].copy_from_slice(&(len as u16).to_be_bytes());
        p[8] = 64; // TTL
        p[9] = libc::IPPROTO_UDP as u8;
        p[12..16].copy_from_slice(&from.ip().octets());
        p[16..20].copy_from_slice(&to.ip().octets());
        let mut sum: u32 = 0;
        for w in p[..20].chunks(2) {
            sum += u32::from(u16::from_be_bytes([w[0], w[1]]));
        }
        while sum > 0xffff {
            sum = (sum & 0xffff) + (sum >> 16);
        }
        p[10..12].copy_from_slice(&(!(sum as u16)).to_be_bytes());
        p[20..22].copy_from_slice(&from.port().to_be_bytes());
        p[22..24].copy_from_slice(&to.port().to_be_bytes());
        p[24..26].copy_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
        // (UDP checksum 0: none, allowed over IPv4.)
        p[28..].copy_from_slice(payload);
        let addr = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: to.port().to_be(),
            sin_addr: libc::in_addr { s_addr: u32::from(*to.ip()).to_be() },
            sin_zero: [0; 8],
        };
        // SAFETY: the buffer and address outlive the call.
        let sent = unsafe {
            libc::sendto(
                self.0,
                p.as_ptr().cast(),
                p.len(),
                0,
                (&addr as *const libc::sockaddr_in).cast(),
                std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
            )
        };
        assert_eq!(sent, p.len() as isize, "raw send: {}", std::io::Error::last_os_error());
    }

    /// The next UDP datagram on the loopback as (source port, destination port, payload), or
    /// None after 20 ms.
    fn recv(&self) -> Option<(u16, u16, Vec<u8>)> {
        let mut buf = [0u8; 2048];
        // SAFETY: recv(2) into a buffer we own.
        let n = unsafe { libc::recv(self.0, buf.as_mut_ptr().cast(), buf.len(), 0) };
        if n < 28 {
            return None;
        }
        let ihl = usize::from(buf[0] & 0x0f) * 4;
        let udp = &buf[ihl..n as usize];
        let port = |i: usize| u16::from_be_bytes([udp[i], udp[i + 1]]);
        Some((port(0), port(2), udp[8..].to_vec()))
    }
}

impl Drop for Raw {
    fn drop(&mut self) {
        // SAFETY: our descriptor, closed once.
        unsafe { libc::close(self.0) };
    }
}

fn state(sequence: u64, x: f64) -> Vec<u8> {
    forged_frame(
        sequence,
        Body::DeviceState(DeviceState {
            x: [x; MAX_DOF],
            v: [0.0; MAX_DOF],
            energy: 0.0,
            hand: None,
        }),
    )
}

/// Counts of what the attacker sent each node and what it captured.
#[derive(Default)]
struct Attack {
    to_device: u64,
    to_ve: u64,
    replayed_to_device: u64,
    captured: Vec<Vec<u8>>,
}

/// The attacker: captures the VE's datagrams to the device all along (a thread of its own),
/// from `start` sends the forgeries (module docs), then plays back the sealed ones it
/// captured; returns when `stop` is set.
fn attack(start: Duration, stop: &Arc<AtomicBool>) -> Attack {
    let captured = Arc::new(std::sync::Mutex::new(Vec::<Vec<u8>>::new()));
    let listener = {
        let (captured, stop) = (Arc::clone(&captured), Arc::clone(stop));
        std::thread::spawn(move || {
            let raw = Raw::open();
            while !stop.load(Ordering::Relaxed) {
                if let Some((from, to, payload)) = raw.recv()
                    && from == VE.port()
                    && to == DEVICE.port()
                {
                    let mut c = captured.lock().unwrap();
                    if c.len() < 20_000 {
                        c.push(payload);
                    }
                }
            }
        })
    };
    let raw = Raw::open();
    let mut a = Attack::default();
    std::thread::sleep(start);
    let mut to_device: Vec<Vec<u8>> =
        (0..1000).map(|i| forged_force(1_000_000_000 + i, 40.0)).collect();
    to_device.push(forged_force(u64::MAX, 40.0));
    to_device.extend((0..40).map(|i| forged_frame(0, Body::hello(5000 + i, 1000.0))));
    to_device.extend((0..1000).map(|i| state((1 << 62) + i, 1.0)));
    to_device.push(forged_force(2, 15.0));
    to_device.extend((0..3000).map(|i| forged_force(3 + i, 1e5)));
    to_device.extend(random_frames(1, 20_000));
    // Forged sealed datagrams (the Data kind, a nonce, noise).
    to_device.extend((0..2000u64).map(|i| {
        let mut d = vec![3u8];
        d.extend((i + 1_000_000).to_le_bytes());
        d.extend((0..60).map(|j| (i as u8).wrapping_mul(31).wrapping_add(j)));
        d
    }));
    let mut to_ve: Vec<Vec<u8>> = (0..1000).map(|i| state(1_000_000_000 + i, 1e6)).collect();
    to_ve.extend((0..40).map(|i| forged_frame(0, Body::hello(7000 + i, 1000.0))));
    to_ve.extend(random_frames(2, 5_000));
    // About 8 datagrams a millisecond for 4 s.
    for (i, d) in to_device.iter().enumerate() {
        raw.send(VE, DEVICE, d);
        a.to_device += 1;
        if let Some(v) = to_ve.get(i) {
            raw.send(DEVICE, VE, v);
            a.to_ve += 1;
        }
        if i % 8 == 7 {
            std::thread::sleep(Duration::from_micros(900));
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
    }
    // The session's own sealed datagrams, played back: each was opened once already. The
    // latest 2000, so that they are of the channel in use: with fig4's delays the device may
    // handshake twice at the start (its first answer comes after its retry), and datagrams
    // of a channel it has left no longer authenticate at all (counted as such, not as
    // replays).
    let replay: Vec<Vec<u8>> = {
        let c = captured.lock().unwrap();
        let data: Vec<&Vec<u8>> = c.iter().filter(|d| d.first() == Some(&3)).collect();
        data[data.len().saturating_sub(2000)..].iter().map(|d| d.to_vec()).collect()
    };
    // (Only while the device runs: a replay sent after it ended reaches nobody, and is not
    // counted.)
    for (i, d) in replay.iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        raw.send(VE, DEVICE, d);
        a.replayed_to_device += 1;
        if i % 8 == 7 {
            std::thread::sleep(Duration::from_micros(900));
        }
    }
    // The rest of the session is captured too, for the lone device of the test.
    listener.join().unwrap();
    a.captured = std::mem::take(&mut *captured.lock().unwrap());
    a
}

/// A sealed fig4 session in `dir` between this namespace's fixed addresses: the `serve` and
/// `device` command lines (the device tracing to the returned CSV) and the device's key
/// options.
struct Session {
    serve: Vec<String>,
    device: Vec<String>,
    device_keys: Vec<String>,
    csv: std::path::PathBuf,
}

impl Session {
    fn new(dir: &std::path::Path) -> Self {
        let (ve_keys, device_keys) = key_options(dir, 1);
        let device_keys = device_keys.into_iter().flatten().collect::<Vec<_>>();
        let csv = dir.join("device.csv");
        let mut serve =
            strings(&["serve", "--scenario", "fig4", "--duration", "30", "--until-bye"]);
        serve.extend(strings(&[
            "--json",
            "--bind",
            &VE.to_string(),
            "--peer",
            &DEVICE.to_string(),
        ]));
        serve.extend(ve_keys);
        // 9 s: the attack starts 2.5 s in and sends 8 datagrams a millisecond at most, about
        // 3.4 s of forgeries and replays even when it gets the cores it asks for; on two
        // loaded cores its sleeps run long, and the replays must still reach a running
        // device.
        let mut device = strings(&["device", "--scenario", "fig4", "--duration", "9", "--json"]);
        device.extend(strings(&["--bind", &DEVICE.to_string(), "--peer", &VE.to_string()]));
        device.extend(device_keys.iter().cloned());
        device.extend(["--trace".to_owned(), csv.display().to_string()]);
        Self { serve, device, device_keys, csv }
    }

    /// The force the device felt (its report `dev`, its trace) is the simulator's, within the
    /// live tube, and x_h exactly the simulator's (as an unattacked session,
    /// tests/live_session.rs).
    fn assert_matches_the_simulator(&self, dev: &serde_json::Value) {
        let steps = dev["steps"].as_u64().unwrap();
        let mut scenario = Scenario::preset("fig4").unwrap();
        scenario.duration = steps as f64 * scenario.dt;
        let sim = simulate(&scenario, CompensatorKind::Mmsp).unwrap();
        let live = read_csv(&self.csv);
        let x_h_err =
            live["x_h"].iter().zip(&sim.x_h).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(x_h_err < 1e-9, "x_h differs from the simulation by {x_h_err}");
        let f_err = tube_error(&live["f_e_recv"], &sim.f_e_recv, 50);
        assert!(f_err < 0.5, "f_e_recv leaves the simulation's tube by {f_err} N: {dev}");
    }
}

#[test]
fn forged_and_replayed_datagrams_from_the_peers_own_address_are_all_dropped() {
    if !inside_own_namespace(
        "forged_and_replayed_datagrams_from_the_peers_own_address_are_all_dropped",
    ) {
        return;
    }
    loopback_up();
    let session = Session::new(&scratch("spoofed"));
    let stop = Arc::new(AtomicBool::new(false));
    let attacker = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || attack(Duration::from_millis(2500), &stop))
    };
    let ve = spawn(&session.serve);
    let dev = spawn(&session.device);
    let (ok, out, err) = finish(dev, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    let attack = attacker.join().unwrap();
    let dev = report(ok, &out, &err);
    let (ok, out, err) = finish(ve, Duration::from_secs(20));
    let ve = report(ok, &out, &err);

    assert!(attack.to_device > 25_000 && attack.to_ve > 5_000, "the attack ran");
    assert!(attack.replayed_to_device > 500, "datagrams captured to replay");
    let p = &dev["packets"];
    assert_eq!(p["security"], "authenticated", "{dev}");
    // Nothing forged got as far as the session layer: no force rejected as implausible, none
    // clamped, no second VE session, the link never lost (Waiting → Connected only).
    assert_eq!(dev["forces_rejected"], 0, "{dev}");
    assert_eq!(dev["forces_clamped"], 0, "{dev}");
    assert_eq!(dev["peer_joins"], 1, "{dev}");
    assert_eq!(dev["link_events"], 1, "{dev}");
    assert_eq!(p["dropped_stale"], 0, "{dev}");
    assert_eq!(p["dropped_too_far"], 0, "{dev}");
    assert_eq!(p["dropped_decode"], 0, "{dev}");
    // Every forgery counted (a datagram the kernel dropped from a full buffer is not).
    let dropped = p["dropped_unauthenticated"].as_u64().unwrap();
    assert!(dropped as f64 >= 0.9 * attack.to_device as f64, "{dropped} of {}", attack.to_device);
    let replayed = p["dropped_replayed"].as_u64().unwrap();
    assert!(replayed as f64 >= 0.9 * attack.replayed_to_device as f64, "{replayed} replays: {dev}");
    assert_eq!(ve["peer_joins"], 1, "{ve}");
    assert_eq!(ve["states_rejected"], 0, "{ve}");
    let ve_dropped = ve["packets"]["dropped_unauthenticated"].as_u64().unwrap();
    assert!(ve_dropped as f64 >= 0.9 * attack.to_ve as f64, "{ve_dropped} of {}", attack.to_ve);
    assert!(ve["peak_f_e"].as_f64().unwrap() < 20.0, "{ve}");

    session.assert_matches_the_simulator(&dev);

    // The whole captured session played to a device with no VE: its handshake answer is for
    // another first message and its sealed forces for keys this device never had, so it
    // connects to nothing and renders nothing.
    let mut lone = strings(&["device", "--scenario", "fig4", "--duration", "2", "--json"]);
    lone.extend(strings(&["--bind", &DEVICE.to_string(), "--peer", &VE.to_string()]));
    lone.extend(strings(&["--wait-for-peer", "3"]));
    lone.extend(session.device_keys);
    let lone = spawn(&lone);
    let raw = Raw::open();
    let started = Instant::now();
    let mut played = 0;
    while started.elapsed() < Duration::from_millis(2500) {
        for d in &attack.captured {
            raw.send(VE, DEVICE, d);
            played += 1;
            if played % 8 == 0 {
                std::thread::sleep(Duration::from_micros(900));
            }
            if started.elapsed() >= Duration::from_millis(2500) {
                break;
            }
        }
    }
    let (ok, out, err) = finish(lone, Duration::from_secs(20));
    assert!(!ok, "the lone device must not start a session: {out}");
    assert!(err.contains("no VE answered within 3.0 s"), "{err}");
    assert!(played > 1000, "{played} datagrams played back");
}

/// Sends datagrams from `from` (not the peer's address) to the device as fast as one thread
/// can, from `start` until `stop`; returns how many were sent and over how long.
fn flood(from: SocketAddrV4, start: Duration, stop: &AtomicBool) -> (u64, Duration) {
    let socket = std::net::UdpSocket::bind(from).unwrap();
    socket.set_nonblocking(true).unwrap();
    std::thread::sleep(start);
    let frame = forged_force(1_000_000_000, 40.0);
    let (began, mut sent) = (Instant::now(), 0u64);
    while !stop.load(Ordering::Relaxed) && began.elapsed() < Duration::from_secs(4) {
        for _ in 0..256 {
            if socket.send_to(&frame, DEVICE).is_ok() {
                sent += 1;
            }
        }
    }
    (sent, began.elapsed())
}

#[test]
fn a_flood_from_a_foreign_address_leaves_the_session_as_it_was() {
    if !inside_own_namespace("a_flood_from_a_foreign_address_leaves_the_session_as_it_was") {
        return;
    }
    loopback_up();
    let session = Session::new(&scratch("flood"));
    let stop = Arc::new(AtomicBool::new(false));
    let flooder = {
        let stop = Arc::clone(&stop);
        let from = SocketAddrV4::new(Ipv4Addr::LOCALHOST, 7999);
        std::thread::spawn(move || flood(from, Duration::from_millis(1500), &stop))
    };
    let ve = spawn(&session.serve);
    let dev = spawn(&session.device);
    let (ok, out, err) = finish(dev, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    let (sent, over) = flooder.join().unwrap();
    let dev = report(ok, &out, &err);
    let (ok, out, err) = finish(ve, Duration::from_secs(20));
    let ve = report(ok, &out, &err);

    let rate = sent as f64 / over.as_secs_f64();
    eprintln!("flood: {sent} datagrams in {over:?} ({rate:.0}/s)\ndevice: {dev}");
    // What makes it a flood: it outnumbered the session's own datagrams (1 kHz each way)
    // fivefold while it lasted, however fast this machine sends.
    assert!(rate > 5.0 * 2_000.0, "not a flood: {sent} datagrams in {over:?}");
    assert!(over > Duration::from_millis(500), "the flood overlapped the session: {over:?}");
    let p = &dev["packets"];
    // The device's socket is connected to the VE: the kernel drops the flood before the
    // socket's buffer (none of it read, none counted here), so it crowds out none of the VE's
    // datagrams and touches nothing: no force from it, no second session, the link never
    // lost. (Unconnected, the same flood cost the device half its forces and its link.)
    assert_eq!(p["dropped_foreign"], 0, "{dev}");
    assert_eq!(p["dropped_decode"], 0, "{dev}");
    assert_eq!(dev["forces_rejected"], 0, "{dev}");
    assert_eq!(dev["forces_clamped"], 0, "{dev}");
    assert_eq!(dev["peer_joins"], 1, "{dev}");
    assert_eq!(dev["link_events"], 1, "{dev}");
    assert_eq!(ve["peer_joins"], 1, "{ve}");
    session.assert_matches_the_simulator(&dev);
}
