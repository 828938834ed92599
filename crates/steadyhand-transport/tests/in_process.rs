//! The in-process link: delivery, bounded queue, disconnection, waiting across threads.

use std::time::Duration;

use steadyhand_transport::{InProcessLink, Link, LinkError, MAX_FRAME_LEN};

#[test]
fn frames_arrive_in_order_both_ways() {
    let (mut a, mut b) = InProcessLink::pair();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for i in 0..10u8 {
        a.send(&[i; 3]).unwrap();
    }
    b.send(b"back").unwrap();
    for i in 0..10u8 {
        assert_eq!(b.try_recv(&mut buf).unwrap(), Some(3));
        assert_eq!(&buf[..3], &[i; 3]);
    }
    assert_eq!(b.try_recv(&mut buf).unwrap(), None);
    assert_eq!(a.try_recv(&mut buf).unwrap(), Some(4));
    assert_eq!((a.stats().sent, b.stats().received), (10, 10));
}

#[test]
fn full_queue_would_block_and_oversize_is_refused() {
    let (mut a, mut b) = InProcessLink::pair_with_capacity(2);
    a.send(b"1").unwrap();
    a.send(b"2").unwrap();
    assert!(matches!(a.send(b"3"), Err(LinkError::WouldBlock)));
    assert!(matches!(a.send(&[0; MAX_FRAME_LEN + 1]), Err(LinkError::FrameTooLarge { .. })));
    assert_eq!(a.stats().send_errors, 2);
    let mut small = [0u8; 0];
    assert!(matches!(b.try_recv(&mut small), Err(LinkError::BufferTooSmall { .. })));
    assert_eq!(b.stats().dropped_oversize, 1);
    assert_eq!(b.pending(), 1);
}

#[test]
fn a_small_queue_reuses_its_slots_in_order_with_each_frames_own_length() {
    // Capacity 3, filled and drained in turns that start at every slot: each frame comes out
    // whole, in order, with its own length (a longer frame's tail left in a reused slot must
    // not show), and a full queue refuses one more at every starting slot.
    let (mut a, mut b) = InProcessLink::pair_with_capacity(3);
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut next = 0u8;
    let mut expected = 0u8;
    // Full bursts start at slots 0, 1, 2 and 1.
    for burst in [3, 1, 3, 1, 3, 2, 3] {
        for _ in 0..burst {
            let len = 1 + usize::from(next % 5) * 50;
            a.send(&vec![next; len]).unwrap();
            next += 1;
        }
        if burst == 3 {
            assert!(matches!(a.send(b"one too many"), Err(LinkError::WouldBlock)));
        }
        assert_eq!(b.pending(), burst);
        for _ in 0..burst {
            let len = 1 + usize::from(expected % 5) * 50;
            assert_eq!(b.try_recv(&mut buf).unwrap(), Some(len));
            assert!(buf[..len].iter().all(|&x| x == expected), "frame {expected}");
            expected += 1;
        }
        assert_eq!(b.try_recv(&mut buf).unwrap(), None);
    }
    assert_eq!((b.stats().received, u64::from(next)), (u64::from(expected), 16));
}

#[test]
fn a_dropped_peer_disconnects_after_the_queue_drains() {
    let (mut a, mut b) = InProcessLink::pair();
    a.send(b"last words").unwrap();
    drop(a);
    let mut buf = [0u8; 32];
    assert_eq!(b.try_recv(&mut buf).unwrap(), Some(10));
    assert!(matches!(b.try_recv(&mut buf), Err(LinkError::Disconnected)));
    assert!(matches!(b.send(b"anyone?"), Err(LinkError::Disconnected)));
}

#[test]
fn recv_timeout_wakes_on_a_frame_from_another_thread_and_times_out_otherwise() {
    let (mut a, mut b) = InProcessLink::pair();
    let mut buf = [0u8; 32];
    // It waits: a frame sent 20 ms into a 2 s wait is caught (a try_recv would miss it)…
    let (mut late, mut waiting) = InProcessLink::pair();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(20));
        late.send(b"late").unwrap();
        late
    });
    assert_eq!(waiting.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap(), Some(4));
    drop(sender.join().unwrap());
    // …and it ends with None when nothing comes.
    assert_eq!(b.recv_timeout(&mut buf, Duration::from_millis(30)).unwrap(), None);
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(10));
        a.send(b"wake").unwrap();
        a
    });
    let n = b.recv_timeout(&mut buf, Duration::from_secs(2)).unwrap();
    assert_eq!(n, Some(4));
    drop(sender.join().unwrap());
}

#[test]
fn a_sleeping_receiver_is_woken_by_every_frame_it_waits_for() {
    // A send notifies only a receiver asleep in recv_timeout: 2000 ping-pongs between two
    // threads that both sleep for every frame, each wait an hour long. A missed wake-up
    // leaves one of them asleep, and the exchange never finishes (a hang bound, as in
    // tests/emulator.rs: nothing here is timed).
    let (done_tx, done) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let (mut a, mut b) = InProcessLink::pair();
        let wait = Duration::from_secs(3600);
        let echo = std::thread::spawn(move || {
            let mut buf = [0u8; 8];
            for i in 0..2000u32 {
                let n = b.recv_timeout(&mut buf, wait).unwrap().expect("ping within the wait");
                assert_eq!(&buf[..n], &i.to_le_bytes());
                b.send(&buf[..n]).unwrap();
            }
            b
        });
        let mut buf = [0u8; 8];
        for i in 0..2000u32 {
            a.send(&i.to_le_bytes()).unwrap();
            let n = a.recv_timeout(&mut buf, wait).unwrap().expect("pong within the wait");
            assert_eq!(&buf[..n], &i.to_le_bytes());
        }
        drop(echo.join().unwrap());
        let _ = done_tx.send(());
    });
    done.recv_timeout(Duration::from_secs(60)).expect("a wake-up was missed: the exchange hung");
}
