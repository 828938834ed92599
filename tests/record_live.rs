//! `demo --record`: both live nodes record their session, and the two files agree with each
//! other frame for frame.

use std::collections::HashSet;
use std::process::Command;

use steadyhand::record::{LINK_METADATA, Recording, schema};
use steadyhand::transport::{Body, PacketKind, decode};

fn frames(rec: &Recording, topic: &str, kind: PacketKind) -> Vec<Vec<u8>> {
    rec.frames
        .get(topic)
        .map(|f| {
            f.iter()
                .filter(|(_, b)| decode(b).is_ok_and(|p| p.kind() == kind))
                .map(|(_, b)| b.to_vec())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn demo_records_both_nodes_and_their_packets_match() {
    let dir = std::env::temp_dir().join(format!("steadyhand-record-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("demo.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_steadyhand"))
        .args(["demo", "--duration", "2", "--delay", "0.05", "--json", "--record"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ve_path = dir.join("demo.ve.mcap");
    assert_eq!(report["recordings"]["ve"]["path"].as_str().unwrap(), ve_path.to_str().unwrap());
    let device_path = report["recordings"]["devices"][0]["path"].as_str();
    assert_eq!(device_path, path.to_str(), "{report}");

    let device = Recording::read(&path).unwrap();
    let ve = Recording::read(&ve_path).unwrap();
    assert!(device.complete && ve.complete);
    assert_eq!(device.session().unwrap()["role"], "device");
    assert_eq!(ve.session().unwrap()["role"], "ve");
    assert_eq!(device.dropped(), Some(0));
    // The demo's throwaway keys sealed the session: said in both sessions' metadata, and the
    // handshake counted on /link (the last record: the device's one handshake, nothing that
    // failed to authenticate).
    for rec in [&device, &ve] {
        assert_eq!(rec.session().unwrap()["security"], "authenticated");
        let link = &rec.tables[schema::LINK];
        let last = |c: &str| *link.column(c).unwrap().last().unwrap();
        assert_eq!(last("authenticated"), 1.0);
        assert!(last("handshakes") >= 1.0);
        assert_eq!(last("dropped_unauthenticated"), 0.0);
        assert_eq!(last("peers_refused"), 0.0);
        // ...and how the handshake ended, in the metadata written at the end.
        let end = &rec.metadata[LINK_METADATA];
        assert_eq!(end["authenticated"], "true");
        assert_eq!(end["handshake"], "completed");
        assert_eq!(end["handshakes"].parse::<f64>().unwrap(), last("handshakes"));
        assert_eq!(end["dropped_unauthenticated"], "0");
        assert_eq!(end["peers_unreadable"], "0");
    }
    let inspected =
        Command::new(env!("CARGO_BIN_EXE_steadyhand")).arg("inspect").arg(&path).output();
    let text = String::from_utf8_lossy(&inspected.unwrap().stdout).into_owned();
    assert!(text.contains("security authenticated · transport udp"), "{text}");

    // The device records every tick it reports, on each per-tick topic.
    let steps = report["users"][0]["steps"].as_u64().unwrap() as usize;
    for topic in [schema::DEVICE, schema::FORCES, schema::DELAYS, schema::LOOP] {
        assert_eq!(device.tables[topic].len(), steps, "{topic}");
    }
    assert!(device.tables[schema::DELAYS].column("tau1").unwrap().iter().all(|&d| d == 0.05));

    // Each DeviceState the VE received is one the device sent, byte for byte, and each force
    // the device received is one the VE sent.
    let sent: HashSet<Vec<u8>> =
        frames(&device, schema::PACKETS_TX, PacketKind::DeviceState).into_iter().collect();
    let got = frames(&ve, schema::PACKETS_RX, PacketKind::DeviceState);
    assert!(got.len() > steps / 2, "the VE received {} of {} states", got.len(), sent.len());
    assert!(got.iter().all(|f| sent.contains(f)));
    let forces: HashSet<Vec<u8>> =
        frames(&ve, schema::PACKETS_TX, PacketKind::EnvironmentForce).into_iter().collect();
    let back = frames(&device, schema::PACKETS_RX, PacketKind::EnvironmentForce);
    assert!(!back.is_empty() && back.iter().all(|f| forces.contains(f)));

    // The recorded x_h is what the DeviceState packets carried, in order.
    let x_h = device.tables[schema::DEVICE].column("x_h_0").unwrap();
    let carried: Vec<f64> = frames(&device, schema::PACKETS_TX, PacketKind::DeviceState)
        .iter()
        .map(|f| match decode(f).unwrap().body {
            Body::DeviceState(s) => s.x[0],
            _ => unreachable!(),
        })
        .collect();
    assert_eq!(carried.as_slice(), x_h);
}
