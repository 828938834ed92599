//! iceoryx2 link tests: two nodes in one process, two processes (the `shm_echo` helper
//! binary), and restarts after the peer was killed with SIGKILL. Every test uses its own
//! service names; every child is reaped.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use steadyhand_transport::packet::{Body, DeviceState, Packet, decode, encode_to_vec};
use steadyhand_transport::shm::{ShmConfig, ShmLinkThreadsafe};
use steadyhand_transport::{Link, MAX_FRAME_LEN, ShmLink, Side};

const WAIT: Duration = Duration::from_secs(5);

fn unique_prefix(test: &str) -> String {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos();
    format!("steadyhand/test/{}/{test}/{nanos}", std::process::id())
}

fn state(seq: u64) -> Vec<u8> {
    let mut s = DeviceState::default();
    s.x[0] = seq as f64 * 0.001;
    let p = Packet { dof: 1, sequence: seq, sent_ns: seq, echo_ns: 0, body: Body::DeviceState(s) };
    encode_to_vec(&p).unwrap()
}

/// The peer process; killed and reaped when dropped.
struct Peer(Child);

impl Peer {
    /// Starts `shm_echo` for `prefix` and waits until it reports its ports exist.
    fn spawn(prefix: &str) -> Peer {
        let mut child = Command::new(env!("CARGO_BIN_EXE_shm_echo"))
            .args([prefix, "environment", "20000"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn shm_echo");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let peer = Peer(child);
        let line = rx.recv_timeout(WAIT).expect("shm_echo did not report ready in time");
        assert_eq!(line.trim(), "ready", "shm_echo failed to start");
        peer
    }

    fn kill(mut self) {
        self.0.kill().unwrap(); // SIGKILL on Unix
        let status = self.0.wait().unwrap();
        assert!(!status.success());
    }

    /// Waits (bounded) for a clean exit.
    fn wait_exit(mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + WAIT;
        loop {
            if let Some(status) = self.0.try_wait().unwrap() {
                return status;
            }
            assert!(Instant::now() < deadline, "shm_echo did not exit");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Sends `frame` until it comes back (the echo's subscriber may connect a moment after it
/// said ready), then returns the echoed bytes.
fn echo_once(link: &mut impl Link, frame: &[u8]) -> Vec<u8> {
    let deadline = Instant::now() + WAIT;
    let mut buf = [0u8; MAX_FRAME_LEN];
    loop {
        link.send(frame).unwrap();
        if let Some(n) = link.recv_timeout(&mut buf, Duration::from_millis(20)).unwrap() {
            return buf[..n].to_vec();
        }
        assert!(Instant::now() < deadline, "no echo");
    }
}

/// A first echo (retried until connected), then 200 ping-pongs that must all come back.
fn ping_pong(link: &mut impl Link, first_seq: u64) {
    let hello = state(first_seq);
    assert_eq!(echo_once(link, &hello), hello);
    // Drain duplicate echoes of the retried first frame.
    let mut buf = [0u8; MAX_FRAME_LEN];
    while link.recv_timeout(&mut buf, Duration::from_millis(20)).unwrap().is_some() {}
    for seq in first_seq + 1..first_seq + 200 {
        let frame = state(seq);
        link.send(&frame).unwrap();
        let n = link.recv_timeout(&mut buf, WAIT).unwrap().expect("echo");
        assert_eq!(decode(&buf[..n]).unwrap().sequence, seq);
        assert_eq!(&buf[..n], &frame[..]);
    }
}

#[test]
fn two_nodes_in_one_process() {
    let prefix = unique_prefix("two_nodes");
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    let mut env = ShmLink::open(Side::Environment, &prefix).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for seq in 0..100 {
        device.send(&state(seq)).unwrap();
        let n = env.recv_timeout(&mut buf, WAIT).unwrap().expect("to_ve");
        assert_eq!(&buf[..n], &state(seq)[..]);
        env.send(&buf[..n]).unwrap();
        let n = device.recv_timeout(&mut buf, WAIT).unwrap().expect("to_device");
        assert_eq!(decode(&buf[..n]).unwrap().sequence, seq);
    }
    // Directions are separate: a sender never hears itself.
    assert_eq!(device.try_recv(&mut buf).unwrap(), None);
    assert_eq!(env.try_recv(&mut buf).unwrap(), None);
    assert_eq!(device.stats().sent, 100);
    assert_eq!(device.stats().received, 100);
    assert_eq!(env.stats().received, 100);
}

#[test]
fn subscriber_buffers_a_burst_of_64() {
    let prefix = unique_prefix("burst");
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    let mut env = ShmLink::open(Side::Environment, &prefix).unwrap();
    for seq in 0..64 {
        device.send(&state(seq)).unwrap();
    }
    let mut buf = [0u8; MAX_FRAME_LEN];
    for seq in 0..64 {
        let n = env.try_recv(&mut buf).unwrap().expect("buffered");
        assert_eq!(decode(&buf[..n]).unwrap().sequence, seq);
    }
    assert_eq!(env.try_recv(&mut buf).unwrap(), None);
    // Beyond the buffer the oldest frames are overwritten: the newest survive.
    for seq in 0..100 {
        device.send(&state(seq)).unwrap();
    }
    let mut last = None;
    let mut count = 0;
    while let Some(n) = env.try_recv(&mut buf).unwrap() {
        last = Some(decode(&buf[..n]).unwrap().sequence);
        count += 1;
    }
    assert_eq!(count, 64);
    assert_eq!(last, Some(99));
}

#[test]
fn recv_timeout_is_bounded() {
    let prefix = unique_prefix("timeout");
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let start = Instant::now();
    assert_eq!(device.recv_timeout(&mut buf, Duration::from_millis(30)).unwrap(), None);
    let waited = start.elapsed();
    assert!(waited >= Duration::from_millis(30) && waited < Duration::from_secs(1), "{waited:?}");
}

#[test]
fn threadsafe_flavour_moves_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<ShmLinkThreadsafe>();
    let config = ShmConfig::new(unique_prefix("threadsafe"));
    let mut device = ShmLinkThreadsafe::with_config(Side::Device, &config).unwrap();
    let mut env = ShmLinkThreadsafe::with_config(Side::Environment, &config).unwrap();
    let echo = std::thread::spawn(move || {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = env.recv_timeout(&mut buf, WAIT).unwrap().expect("frame");
        env.send(&buf[..n]).unwrap();
        env
    });
    let frame = state(1);
    device.send(&frame).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = device.recv_timeout(&mut buf, WAIT).unwrap().expect("echo");
    assert_eq!(&buf[..n], &frame[..]);
    // Dropped only now: a publisher's frames are readable only while it exists, until the
    // subscriber has mapped its data segment (see the module docs of `shm`).
    drop(echo.join().unwrap());
}

#[test]
fn two_processes_exchange_frames() {
    let prefix = unique_prefix("two_processes");
    let peer = Peer::spawn(&prefix);
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    ping_pong(&mut device, 1);
    device.send(b"quit").unwrap();
    assert!(peer.wait_exit().success());
}

#[test]
fn restart_after_the_peer_was_killed() {
    let prefix = unique_prefix("restart");
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    let first = Peer::spawn(&prefix);
    ping_pong(&mut device, 1);
    first.kill();

    let second = Peer::spawn(&prefix);
    ping_pong(&mut device, 1000);
    device.send(b"quit").unwrap();
    assert!(second.wait_exit().success());
}

#[test]
fn restart_after_a_lone_creator_was_killed() {
    // The killed process created the services and was their only user: its stale node and
    // services must not stop the next one.
    let prefix = unique_prefix("lone_creator");
    Peer::spawn(&prefix).kill();
    let second = Peer::spawn(&prefix);
    let mut device = ShmLink::open(Side::Device, &prefix).unwrap();
    ping_pong(&mut device, 1);
    device.send(b"quit").unwrap();
    assert!(second.wait_exit().success());
}

#[test]
fn every_way_of_waiting_gets_every_frame_of_a_peer_process() {
    use steadyhand_transport::Wait;
    let prefix = unique_prefix("waits");
    let _peer = Peer::spawn(&prefix);
    let mut link = ShmLink::open(Side::Device, &prefix).unwrap();
    let hello = state(1);
    assert_eq!(echo_once(&mut link, &hello), hello);
    let mut buf = [0u8; MAX_FRAME_LEN];
    while link.recv_timeout(&mut buf, Duration::from_millis(20)).unwrap().is_some() {}
    let waits = [Wait::Spin, Wait::Block, Wait::SpinThenBlock(Duration::from_micros(50))];
    for (i, wait) in waits.into_iter().enumerate() {
        for k in 0..100 {
            let seq = 1000 * (i as u64 + 1) + k;
            link.send(&state(seq)).unwrap();
            let n = link.recv_wait(&mut buf, WAIT, wait).unwrap().expect("echo");
            assert_eq!(decode(&buf[..n]).unwrap().sequence, seq, "{wait}");
        }
        assert_eq!(link.recv_wait(&mut buf, Duration::from_millis(5), wait).unwrap(), None);
    }
}

#[test]
fn a_receiver_asleep_on_the_wake_up_event_gets_the_frame_sent_during_its_wait() {
    let prefix = unique_prefix("wake");
    let config = ShmConfig::new(&prefix);
    let mut device = ShmLinkThreadsafe::with_config(Side::Device, &config).unwrap();
    let mut env = ShmLinkThreadsafe::with_config(Side::Environment, &config).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    // The first wait makes the listener; from then on each send wakes it.
    assert_eq!(env.recv_timeout(&mut buf, Duration::from_millis(1)).unwrap(), None);
    let sender = std::thread::spawn(move || {
        for seq in 0..20 {
            std::thread::sleep(Duration::from_millis(10));
            device.send(&state(seq)).unwrap();
        }
        device
    });
    for seq in 0..20 {
        // Each frame comes during a wait begun before it was sent. (How soon the event wakes
        // the sleeper is a latency: the round-trip bench's blocking rows measure it.)
        let n = env.recv_timeout(&mut buf, WAIT).unwrap().expect("the frame sent meanwhile");
        assert_eq!(decode(&buf[..n]).unwrap().sequence, seq);
    }
    drop(sender.join().unwrap());
}
