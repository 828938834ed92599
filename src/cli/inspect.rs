//! `steadyhand inspect FILE.mcap`: what a recording holds (channels, message counts, time
//! range, drops, packets by kind) and the metrics recomputed from it; `--csv` exports.
//!
//! A simulation recording holds the whole trace, so the report has the full [`Metrics`] of
//! `steadyhand sim`, recomputed from the file, and `--csv` writes the same CSV as `sim --csv`.
//! A live node sees only its half of the loop: the report then has the peaks and the bounded
//! verdict the node itself judges by (device: force ratio, finiteness and position; VE:
//! finiteness and position), the loop's period error from `/loop`, and `--csv` writes the
//! per-tick signals joined by log time.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use clap::Args;
use serde::Serialize;
use serde_json::{Value, json};
use steadyhand::record::shared::USERS_METADATA;
use steadyhand::record::{Recording, Table, schema};
use steadyhand::transport::decode;
use steadyhand::{BoundednessRule, Metrics};

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The recording (written by `--record`).
    file: PathBuf,
    /// Export to CSV: the simulated trace (the columns of `sim --csv`) if the file holds one,
    /// otherwise the per-tick signals joined by log time; with `--topic`, that topic alone.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// With `--csv`: export this JSON topic (e.g. /loop), one row per message.
    #[arg(long, requires = "csv")]
    topic: Option<String>,
    /// Print the report as one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct ChannelRow {
    topic: String,
    message_encoding: String,
    schema: String,
    messages: u64,
    bad_messages: u64,
    first_s: Option<f64>,
    last_s: Option<f64>,
}

fn seconds(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// The `q` quantile of `values` (nearest rank), NaNs left out.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// Peak Euclidean norm of vector field `name` of `table` (columns `name_0..`), and whether
/// every value was finite; `None` if the table has no such field.
fn peak_norm(table: Option<&Table>, name: &str, dof: usize) -> Option<(f64, bool)> {
    let table = table?;
    let cols: Vec<&[f64]> =
        (0..dof).map(|i| table.column(&format!("{name}_{i}"))).collect::<Option<_>>()?;
    let mut peak = 0.0f64;
    let mut finite = true;
    for k in 0..table.len() {
        let sq: f64 = cols.iter().map(|c| c[k] * c[k]).sum();
        finite &= sq.is_finite();
        peak = peak.max(sq.sqrt());
    }
    Some((peak, finite))
}

/// What a live node's recording says about the session: of the node (`prefix` empty) or of
/// one user of a shared recording (`prefix` `/users/{i}`, whose topics are under it).
fn live_summary(rec: &Recording, prefix: &str) -> Value {
    let dof = rec.dof().unwrap_or(1);
    let tables = |t: &str| rec.tables.get(&format!("{prefix}{t}"));
    let mut peaks = serde_json::Map::new();
    let mut all_finite = true;
    let mut peak = |key: &str, topic: &str, field: &str| {
        let p = peak_norm(tables(topic), field, dof);
        if let Some((value, finite)) = p {
            all_finite &= finite;
            peaks.insert(key.to_owned(), json!(value));
        }
        p.map(|(v, _)| v)
    };
    let x_m = peak("peak_x_m", schema::DEVICE, "x_m");
    let f_h = peak("peak_f_h", schema::FORCES, "f_h");
    let f_e_recv = peak("peak_f_e_recv", schema::FORCES, "f_e_recv");
    let _force = peak("peak_force", schema::FORCES, "force");
    let f_e = peak("peak_f_e", schema::FORCES, "f_e");
    let x_e = peak("peak_x_e", schema::ENVIRONMENT, "x_e");
    let rule = BoundednessRule::default();
    let bounded = match (f_h, f_e_recv, x_m) {
        // The device's own verdict (as its report judges it).
        (Some(f_h), Some(f_e_recv), Some(x_m)) => Some(rule.judge(all_finite, f_e_recv, f_h, x_m)),
        // The VE's: everything finite, the probe within the position limit.
        _ => x_e.map(|x_e| all_finite && x_e <= rule.position_limit && f_e.is_some()),
    };
    let mut out = json!({ "all_finite": all_finite, "bounded": bounded });
    for (k, v) in peaks {
        out[k] = v;
    }
    if let Some(l) = tables(schema::LOOP)
        && let Some(errors) = l.column("period_error_us")
    {
        let mut sorted: Vec<f64> = errors.iter().copied().filter(|v| !v.is_nan()).collect();
        sorted.sort_by(f64::total_cmp);
        let rate = rec.session().and_then(|s| s.get("rate_hz")?.parse::<f64>().ok());
        let period_us = rate.map_or(1000.0, |r| 1e6 / r);
        let overruns = sorted.iter().filter(|&&e| e > period_us).count();
        out["loop"] = json!({
            "ticks": l.len(),
            "period_error_p50_us": quantile(&sorted, 0.5),
            "period_error_p99_us": quantile(&sorted, 0.99),
            "period_error_p999_us": quantile(&sorted, 0.999),
            "period_error_max_us": sorted.last().copied().unwrap_or(0.0),
            "periods_over_twice_nominal": overruns,
        });
    }
    out
}

/// Packets per kind on each packet topic (and how many did not decode).
fn packet_kinds(rec: &Recording) -> Value {
    let mut out = serde_json::Map::new();
    for (topic, frames) in &rec.frames {
        let mut kinds: BTreeMap<&str, u64> = BTreeMap::new();
        for (_, bytes) in frames.iter() {
            let name = decode(bytes).map_or("undecodable", |p| p.kind().name());
            *kinds.entry(name).or_default() += 1;
        }
        out.insert(topic.clone(), json!(kinds));
    }
    Value::Object(out)
}

fn report(args: &InspectArgs, rec: &Recording) -> Value {
    let channels: Vec<ChannelRow> = rec
        .channels
        .values()
        .map(|c| ChannelRow {
            topic: c.topic.clone(),
            message_encoding: c.message_encoding.clone(),
            schema: c.schema_name.clone(),
            messages: c.messages,
            bad_messages: c.bad_messages,
            first_s: c.first_log_time.map(seconds),
            last_s: c.last_log_time.map(seconds),
        })
        .collect();
    let range = rec.time_range().map(|(a, b)| [seconds(a), seconds(b)]);
    let mut out = json!({
        "file": args.file,
        "complete": rec.complete,
        "stopped_at": rec.stopped_at,
        "session": rec.session(),
        "channels": channels,
        "messages": rec.message_count(),
        "time_range_s": range,
        "dropped_records": rec.dropped(),
        "packets": packet_kinds(rec),
    });
    match rec.trace() {
        Ok(trace) => out["metrics"] = json!(Metrics::of(&trace)),
        Err(_) => out["live"] = live_summary(rec, ""),
    }
    // A shared recording: each user's signals are under /users/{i}/.
    if let Some(users) = rec.metadata.get(USERS_METADATA) {
        let k: usize = users.get("users").and_then(|n| n.parse().ok()).unwrap_or(0);
        let rows: Vec<Value> = (0..k)
            .map(|i| {
                let mut row = live_summary(rec, &format!("/users/{i}"));
                row["user"] = json!(i);
                row["name"] = json!(users.get(&format!("user.{i}")));
                row
            })
            .collect();
        out["users"] = json!(rows);
    }
    out
}

fn print_report(r: &Value, metrics: Option<&Metrics>) {
    let s = &r["session"];
    let status = if r["complete"] == true {
        "complete".to_owned()
    } else {
        format!("not finished (read up to: {})", r["stopped_at"].as_str().unwrap_or("end of file"))
    };
    println!("{} · {status}", r["file"].as_str().unwrap_or(""));
    if s.is_object() {
        let g = |k: &str| s[k].as_str().unwrap_or("?").to_owned();
        println!(
            "  {} · scenario {} · compensator {} · {} DOF · dt {} s · seed {} · steadyhand {} · wire v{}",
            g("role"),
            g("scenario_name"),
            g("compensator"),
            g("dof"),
            g("dt"),
            g("seed"),
            g("steadyhand_version"),
            g("wire_version")
        );
        // A live session says how its datagrams were protected (older recordings do not).
        if let Some(security) = s["security"].as_str() {
            println!("  security {security} · transport {}", g("transport"));
        }
    }
    println!(
        "  {:<18} {:<16} {:<28} {:>9} {:>11} {:>11}",
        "channel", "encoding", "schema", "messages", "first (s)", "last (s)"
    );
    for c in r["channels"].as_array().into_iter().flatten() {
        let t = |k: &str| c[k].as_f64().map_or("-".to_owned(), |v| format!("{v:.3}"));
        println!(
            "  {:<18} {:<16} {:<28} {:>9} {:>11} {:>11}",
            c["topic"].as_str().unwrap_or(""),
            c["message_encoding"].as_str().unwrap_or(""),
            c["schema"].as_str().unwrap_or(""),
            c["messages"].to_string(),
            t("first_s"),
            t("last_s")
        );
    }
    if let Some([a, b]) = r["time_range_s"].as_array().map(|v| [v[0].as_f64(), v[1].as_f64()])
        && let (Some(a), Some(b)) = (a, b)
    {
        println!("  time range   {a:.3} – {b:.3} s ({:.3} s), {} messages", b - a, r["messages"]);
    }
    match r["dropped_records"].as_u64() {
        Some(n) => println!("  dropped      {n} records (recorder queue full)"),
        // (A recording cut off before its recorder's counters says nothing of them.)
        None => println!("  dropped      unknown (the recording does not say)"),
    }
    for (topic, kinds) in r["packets"].as_object().into_iter().flatten() {
        let list: Vec<String> =
            kinds.as_object().into_iter().flatten().map(|(k, n)| format!("{k} {n}")).collect();
        println!("  {topic:<12} {}", list.join(" · "));
    }
    if let Some(m) = metrics {
        println!("  metrics recomputed from the recorded trace");
        for (name, value, unit) in m.table() {
            println!("    {name:<26} {value:>14} {unit}");
        }
    }
    if let Some(l) = r["live"].as_object() {
        println!("  this node's half of the loop (recomputed from the recording)");
        print_summary(l);
    }
    for u in r["users"].as_array().into_iter().flatten() {
        let name = u["name"].as_str().unwrap_or("?");
        println!("  user {} ({name}), under /users/{}/", u["user"], u["user"]);
        if let Some(u) = u.as_object() {
            print_summary(u);
        }
    }
}

fn print_summary(summary: &serde_json::Map<String, Value>) {
    for (k, v) in summary {
        if let Some(inner) = v.as_object() {
            for (k2, v2) in inner {
                println!("    {:<34} {:>14}", format!("{k}.{k2}"), number(v2));
            }
        } else if k != "user" && k != "name" {
            println!("    {k:<34} {:>14}", number(v));
        }
    }
}

/// A JSON value for the table: floats with 4 decimals, what the recording does not hold
/// (null) as `unknown`, the rest as JSON.
fn number(v: &Value) -> String {
    match v.as_f64() {
        Some(f) if v.is_f64() => format!("{f:.4}"),
        _ if v.is_null() => "unknown".to_owned(),
        _ => v.to_string(),
    }
}

fn write_row(w: &mut impl Write, values: impl IntoIterator<Item = f64>) -> std::io::Result<()> {
    let line: Vec<String> = values.into_iter().map(|v| v.to_string()).collect();
    writeln!(w, "{}", line.join(","))
}

fn write_table(w: &mut impl Write, table: &Table) -> std::io::Result<()> {
    let mut header = vec!["log_time_s".to_owned()];
    header.extend(table.names().iter().cloned());
    writeln!(w, "{}", header.join(","))?;
    let cols: Vec<&[f64]> = table.names().iter().filter_map(|n| table.column(n)).collect();
    for k in 0..table.len() {
        write_row(w, std::iter::once(seconds(table.log_time[k])).chain(cols.iter().map(|c| c[k])))?;
    }
    Ok(())
}

/// The per-tick topics joined by log time: rows of the node's state topic (/device or /ve),
/// with the /forces and /delays message of the same tick (NaN where there is none).
fn write_joined(w: &mut impl Write, rec: &Recording) -> Result<(), Box<dyn std::error::Error>> {
    let primary = [schema::DEVICE, schema::ENVIRONMENT]
        .into_iter()
        .find(|t| rec.tables.get(*t).is_some_and(|t| !t.is_empty()))
        .ok_or("the recording has no /device or /ve messages to export")?;
    let topics: Vec<(&str, &Table)> = [primary, schema::FORCES, schema::DELAYS]
        .into_iter()
        .filter_map(|t| Some((t, rec.tables.get(t)?)))
        .collect();
    let mut header = vec!["log_time_s".to_owned()];
    for (topic, table) in &topics {
        let prefix = topic.trim_start_matches('/');
        header.extend(table.names().iter().map(|n| format!("{prefix}.{n}")));
    }
    writeln!(w, "{}", header.join(","))?;
    let base = topics[0].1;
    let mut cursor = vec![0usize; topics.len()];
    for k in 0..base.len() {
        let t = base.log_time[k];
        let mut row = vec![seconds(t)];
        for (i, (_, table)) in topics.iter().enumerate() {
            while cursor[i] < table.len() && table.log_time[cursor[i]] < t {
                cursor[i] += 1;
            }
            let hit = cursor[i] < table.len() && table.log_time[cursor[i]] == t;
            for name in table.names() {
                let col = table.column(name).unwrap_or_default();
                row.push(if hit { col[cursor[i]] } else { f64::NAN });
            }
            if hit {
                cursor[i] += 1;
            }
        }
        write_row(w, row)?;
    }
    Ok(())
}

fn export(
    args: &InspectArgs,
    rec: &Recording,
    path: &PathBuf,
) -> Result<(), Box<dyn std::error::Error>> {
    let file = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let mut w = BufWriter::new(file);
    match (&args.topic, rec.trace()) {
        (Some(topic), _) => {
            let table = rec.tables.get(topic.as_str()).ok_or_else(|| {
                let known: Vec<&str> = rec.tables.keys().map(String::as_str).collect();
                format!("no JSON messages on {topic} (topics with messages: {})", known.join(", "))
            })?;
            write_table(&mut w, table)?;
        }
        (None, Ok(trace)) => trace.write_csv(&mut w)?,
        (None, Err(_)) => write_joined(&mut w, rec)?,
    }
    w.flush()?;
    Ok(())
}

pub fn run(args: InspectArgs) -> Result<(), Box<dyn std::error::Error>> {
    let rec = Recording::read(&args.file)?;
    let r = report(&args, &rec);
    if let Some(path) = &args.csv {
        export(&args, &rec, path)?;
    }
    if args.json {
        println!("{r}");
    } else {
        let metrics = rec.trace().ok().map(|t| Metrics::of(&t));
        print_report(&r, metrics.as_ref());
    }
    Ok(())
}
