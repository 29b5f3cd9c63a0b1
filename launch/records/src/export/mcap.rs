//! `run.mcap`: a results directory as one MCAP file that Foxglove opens without ROS, built
//! from what the run committed (`trajectory.csv`, `formation.csv`, `summary.json`'s events,
//! `scenario.toml`), so a killed process cannot leave a broken file; it appears under its name
//! only when complete.
//!
//! Channels (JSON messages, `jsonschema` schemas, see [`super::schemas`]), every message
//! stamped with its simulated time (log and publish time, ns from t = 0):
//! - `/vehicles/ID/pose` (`foxglove.PoseInFrame`, frame `world`): x, y and the heading as a yaw
//!   quaternion, one message per row of the vehicle;
//! - `/vehicles/ID/estimate` (`foxglove.PoseInFrame`): what the vehicle believed, when the
//!   scenario's navigation is not exact;
//! - `/vehicles/ID/control` (`shoal.VehicleControl`): commanded `(u_i1, u_i2)`, applied inputs,
//!   saturation flags, body velocities, the current it swam in;
//! - `/formation` (`shoal.Formation`): center, desired center, shape and center errors,
//!   vehicles in formation, one message per coordinator tick;
//! - `/formation/polygons` (`foxglove.SceneUpdate`): the desired (grey) and the actual (blue)
//!   formation polygon, at ticks at most [`POLYGON_PERIOD_S`] apart;
//! - `/vehicles/ID/packets` (`shoal.Packets`): with the law on the vehicles over a link, the
//!   vehicle's packets sent, heard and missed so far, at each tick they change;
//! - `/events` (`foxglove.Log`): faults, detections, reconfigurations, recoveries.
//!
//! The world frame is the scenario's (x, y) plane seen from above with z up, psi about z; the
//! file also holds a `shoal.run` metadata record and `scenario.toml` and `summary.json` as
//! attachments.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::Vector2;
use serde::Serialize;
use shoal_core::event::Event;
use shoal_core::record::{FormationRow, TrajectoryRow};
use shoal_core::scenario::Scenario;

use super::messages::*;
use super::schemas;
use crate::event_words::{self, Severity};
use crate::summary::Summary;
use shoal_base::output::AtomicFile;

/// The file's name in a results directory.
pub const FILE_NAME: &str = "run.mcap";

/// What [`write_run_mcap`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct McapStats {
    /// Messages, all channels.
    pub messages: u64,
    /// Channels.
    pub channels: usize,
    /// Size of the file, bytes.
    pub bytes: u64,
}

/// The MCAP writer over a results directory's temporary file, with the ids of its channels
/// and the next sequence number of each.
struct Sink<W: Write + std::io::Seek> {
    writer: mcap::Writer<W>,
    sequence: BTreeMap<u16, u32>,
}

impl<W: Write + std::io::Seek> Sink<W> {
    fn channel(&mut self, schema: u16, topic: &str) -> Result<u16> {
        self.writer
            .add_channel(schema, topic, "json", &BTreeMap::new())
            .with_context(|| format!("adding the MCAP channel {topic}"))
    }

    /// Writes a batch of messages, numbering each channel's from 1.
    fn write_batch(&mut self, batch: &Batch) -> Result<()> {
        let mut start = 0;
        for &(channel, ns, end) in &batch.items {
            let seq = self.sequence.entry(channel).or_insert(0);
            *seq += 1;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: *seq,
                log_time: ns,
                publish_time: ns,
            };
            self.writer
                .write_to_known_channel(&header, &batch.data[start..end])
                .context("writing an MCAP message")?;
            start = end;
        }
        Ok(())
    }
}

/// Serialised messages on their way to the writer: their bytes end to end, and per message
/// its channel, its time (ns) and where its bytes end.
#[derive(Default)]
struct Batch {
    data: Vec<u8>,
    items: Vec<(u16, u64, usize)>,
}

/// Messages per [`Batch`].
const BATCH_MESSAGES: usize = 4096;

/// The reading and serialising half of the export, on a thread of its own: it hands batches
/// to the writer, which compresses them meanwhile (the two halves cost about the same).
struct Producer {
    batch: Batch,
    to_writer: std::sync::mpsc::SyncSender<Batch>,
}

impl Producer {
    /// Queues `message` on `channel` at `ns` (log and publish time).
    fn put(&mut self, channel: u16, ns: u64, message: &impl Serialize) -> Result<()> {
        serde_json::to_writer(&mut self.batch.data, message)
            .context("serialising an MCAP message")?;
        self.batch.items.push((channel, ns, self.batch.data.len()));
        if self.batch.items.len() >= BATCH_MESSAGES {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        let full = std::mem::take(&mut self.batch);
        self.to_writer
            .send(full)
            .map_err(|_| anyhow::anyhow!("the MCAP writer stopped"))
    }
}

/// The channels of every kind of message.
struct Channels {
    vehicles: BTreeMap<u32, VehicleChannels>,
    formation: u16,
    polygons: u16,
    events: u16,
}

/// The channels of one vehicle.
struct VehicleChannels {
    pose: u16,
    control: u16,
    estimate: Option<u16>,
    packets: Option<u16>,
}

/// Writes `DIR/run.mcap` from the results in `dir` (see the module's documentation).
pub fn write_run_mcap(dir: &Path) -> Result<McapStats> {
    let scenario_path = dir.join("scenario.toml");
    let sc = Scenario::load(&scenario_path)
        .with_context(|| format!("reading {}", scenario_path.display()))?;
    let summary = Summary::read(&dir.join("summary.json"))?;
    let dest = dir.join(FILE_NAME);
    let mut file = AtomicFile::create(&dest)?;
    let (messages, channels) = {
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // The fastest level: the JSON compresses about 6x at it, and the export of the
            // paper's 300 s triangle is to take under a second.
            .compression_level(1)
            // No worker threads: measured slower here, and a sweep writes several at once.
            .compression_threads(0)
            .create(file.seekable()?)
            .context("starting run.mcap")?;
        let mut sink = Sink {
            writer,
            sequence: BTreeMap::new(),
        };
        write_records(&mut sink, dir, &sc, &summary)?;
        let s = sink.writer.finish().context("finishing run.mcap")?;
        (s.stats.map_or(0, |st| st.message_count), s.channels.len())
    };
    file.commit()?;
    let bytes = std::fs::metadata(&dest)
        .with_context(|| format!("reading the size of {}", dest.display()))?
        .len();
    Ok(McapStats {
        messages,
        channels,
        bytes,
    })
}

fn write_records<W: Write + std::io::Seek>(
    sink: &mut Sink<W>,
    dir: &Path,
    sc: &Scenario,
    summary: &Summary,
) -> Result<()> {
    let add = |sink: &mut Sink<W>, schema: serde_json::Value| -> Result<u16> {
        let name = schema["title"].as_str().unwrap_or("schema").to_owned();
        let data = serde_json::to_vec(&schema).context("serialising a schema")?;
        sink.writer
            .add_schema(&name, "jsonschema", &data)
            .with_context(|| format!("adding the MCAP schema {name}"))
    };
    let pose_schema = add(sink, schemas::pose_in_frame())?;
    let control_schema = add(sink, schemas::vehicle_control())?;
    let formation_schema = add(sink, schemas::formation())?;
    let scene_schema = add(sink, schemas::scene_update())?;
    let log_schema = add(sink, schemas::log())?;
    let packets_schema = if sc.formation_layout().packets {
        Some(add(sink, schemas::packets())?)
    } else {
        None
    };

    write_metadata(sink, dir, sc, summary)?;

    let estimates = sc.trajectory_columns().estimate;
    let mut vehicles = BTreeMap::new();
    for v in &sc.vehicles {
        let id = v.vehicle_id;
        let channels = VehicleChannels {
            pose: sink.channel(pose_schema, &format!("/vehicles/{id}/pose"))?,
            control: sink.channel(control_schema, &format!("/vehicles/{id}/control"))?,
            estimate: if estimates {
                Some(sink.channel(pose_schema, &format!("/vehicles/{id}/estimate"))?)
            } else {
                None
            },
            packets: match packets_schema {
                Some(s) => Some(sink.channel(s, &format!("/vehicles/{id}/packets"))?),
                None => None,
            },
        };
        vehicles.insert(id, channels);
    }
    let channels = Channels {
        vehicles,
        formation: sink.channel(formation_schema, "/formation")?,
        polygons: sink.channel(scene_schema, "/formation/polygons")?,
        events: sink.channel(log_schema, "/events")?,
    };
    let (to_writer, batches) = std::sync::mpsc::sync_channel::<Batch>(4);
    std::thread::scope(|scope| {
        let producer = scope.spawn(move || {
            let mut out = Producer {
                batch: Batch::default(),
                to_writer,
            };
            produce(&mut out, dir, sc, summary, &channels)?;
            out.flush()
        });
        let written = batches.iter().try_for_each(|b| sink.write_batch(&b));
        // A failed writer drops its end first, so the producer stops at its next batch.
        drop(batches);
        let produced = producer
            .join()
            .map_err(|_| anyhow::anyhow!("the MCAP export's reader panicked"))?;
        written.and(produced)
    })
}

/// Reads the run's rows and events in time order and queues their messages.
fn produce(
    sink: &mut Producer,
    dir: &Path,
    sc: &Scenario,
    summary: &Summary,
    channels: &Channels,
) -> Result<()> {
    let Channels {
        vehicles,
        formation,
        polygons,
        events: events_channel,
    } = channels;
    let (formation, polygons, events_channel) = (*formation, *polygons, *events_channel);
    let mut events: Vec<&Event> = summary.events.iter().collect();
    events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let mut events = events.into_iter().peekable();

    // The rows are merged in time: every vehicle row at or before a tick is written before
    // the tick's formation messages, which draw the latest position of each vehicle.
    let traj_path = dir.join("trajectory.csv");
    let mut rows = TrajectoryRow::read(&traj_path)?.peekable();
    let mut latest: BTreeMap<u32, (f64, [f64; 2])> = BTreeMap::new();
    let period_s = sc.control_period_s();
    let mut write_rows_until = |sink: &mut Producer,
                                latest: &mut BTreeMap<u32, (f64, [f64; 2])>,
                                until_s: f64|
     -> Result<()> {
        while let Some(next) = rows.peek() {
            match next {
                Ok(r) if r.t_s > until_s => break,
                _ => {}
            }
            let Some(row) = rows.next() else { break };
            let row = row?;
            let Some(ch) = vehicles.get(&row.vehicle_id) else {
                anyhow::bail!(
                    "{}: vehicle {} is not in the scenario",
                    traj_path.display(),
                    row.vehicle_id
                );
            };
            let (pose, control, estimate) = (ch.pose, ch.control, ch.estimate);
            write_vehicle_row(sink, &row, pose, control, estimate)?;
            latest.insert(row.vehicle_id, (row.t_s, [row.x_m, row.y_m]));
        }
        Ok(())
    };
    let formation_path = dir.join("formation.csv");
    let polygon_stride = polygon_stride(period_s);
    let counts = packet_columns(&formation_path, sc)?;
    let mut last_counts: Vec<Option<[u64; 3]>> = vec![None; sc.n()];
    for (tick, f) in (0u64..).zip(FormationRow::read(&formation_path)?) {
        let f = f?;
        // Half a step of slack: the two files print the same instants.
        write_rows_until(sink, &mut latest, f.t_s + 0.5 * sc.dt_s)?;
        while let Some(e) = events.next_if(|e| e.t_s <= f.t_s) {
            write_event(sink, events_channel, e)?;
        }
        let ns = Time::ns(f.t_s);
        sink.put(
            formation,
            ns,
            &FormationMessage {
                timestamp: Time::of_ns(ns),
                center_m: Vector2Json {
                    x: f.center_m[0],
                    y: f.center_m[1],
                },
                desired_center_m: Vector2Json {
                    x: f.desired_center_m[0],
                    y: f.desired_center_m[1],
                },
                shape_error_m: f.shape_error_m,
                center_error_m: f.center_error_m,
                n_active: f.n_active,
            },
        )?;
        if tick.is_multiple_of(polygon_stride) {
            let scene = polygons_at(sc, f.t_s, ns, &latest, period_s);
            sink.put(polygons, ns, &scene)?;
        }
        let row = usize::try_from(tick).ok().and_then(|t| counts.get(t));
        for (i, c) in row.into_iter().flatten().enumerate() {
            let Some(ch) = vehicles.get(&(i as u32 + 1)).and_then(|v| v.packets) else {
                continue;
            };
            if last_counts[i] != Some(*c) {
                last_counts[i] = Some(*c);
                let [sent, heard, missed] = *c;
                let m = PacketsMessage {
                    timestamp: Time::of_ns(ns),
                    sent,
                    heard,
                    missed,
                };
                sink.put(ch, ns, &m)?;
            }
        }
    }
    write_rows_until(sink, &mut latest, f64::INFINITY)?;
    for e in events {
        write_event(sink, events_channel, e)?;
    }
    Ok(())
}

fn write_vehicle_row(
    sink: &mut Producer,
    row: &TrajectoryRow,
    pose: u16,
    control: u16,
    estimate: Option<u16>,
) -> Result<()> {
    let ns = Time::ns(row.t_s);
    let timestamp = Time::of_ns(ns);
    sink.put(
        pose,
        ns,
        &PoseInFrame {
            timestamp,
            frame_id: WORLD,
            pose: Pose::planar(row.x_m, row.y_m, row.psi_rad),
        },
    )?;
    if let (Some(ch), Some(x), Some(y), Some(psi)) =
        (estimate, row.est_x_m, row.est_y_m, row.est_psi_rad)
    {
        sink.put(
            ch,
            ns,
            &PoseInFrame {
                timestamp,
                frame_id: WORLD,
                pose: Pose::planar(x, y, psi),
            },
        )?;
    }
    let current_mps = match (row.current_x_mps, row.current_y_mps) {
        (Some(x), Some(y)) => Some(Vector2Json { x, y }),
        _ => None,
    };
    sink.put(
        control,
        ns,
        &VehicleControl {
            timestamp,
            u1_mps2: row.u1_mps2,
            u2_mps2: row.u2_mps2,
            surge_force_n: row.surge_force_n,
            yaw_moment_nm: row.yaw_moment_nm,
            psi_rad: row.psi_rad,
            psi_d_rad: row.psi_d_rad,
            u_mps: row.u_mps,
            v_mps: row.v_mps,
            r_radps: row.r_radps,
            surge_saturated: row.surge_saturated != 0,
            yaw_saturated: row.yaw_saturated != 0,
            current_mps,
        },
    )
}

/// At most this often the polygons are drawn, s of simulated time: at the paper's 100 Hz
/// ticks they would be two thirds of the file, and a 3D panel shows no more at 10 Hz.
pub const POLYGON_PERIOD_S: f64 = 0.1;

/// Every how many coordinator ticks of `period_s` the polygons are drawn (the first tick's
/// always).
pub fn polygon_stride(period_s: f64) -> u64 {
    let stride = (POLYGON_PERIOD_S / period_s).round();
    if stride.is_finite() && stride >= 1.0 {
        stride as u64
    } else {
        1
    }
}

/// Each row's packet counts of `formation.csv` ([sent, heard, missed] per vehicle), when the
/// run logged them; none otherwise.
fn packet_columns(path: &Path, sc: &Scenario) -> Result<Vec<Vec<[u64; 3]>>> {
    if !sc.formation_layout().packets {
        return Ok(Vec::new());
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let first = header
        .iter()
        .position(|h| *h == "sent_1")
        .with_context(|| format!("{}: no packet columns", path.display()))?;
    lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (0..sc.n())
                .map(|i| {
                    let mut c = [0u64; 3];
                    for (k, v) in c.iter_mut().enumerate() {
                        *v = f
                            .get(first + 3 * i + k)
                            .and_then(|x| x.parse().ok())
                            .with_context(|| format!("{}: a packet count", path.display()))?;
                    }
                    Ok(c)
                })
                .collect()
        })
        .collect()
}

/// The desired polygon (the full formation's slots about q_cd(t)) and the actual one (the
/// vehicles heard of within a control period of `t_s`, in id order) at a tick.
fn polygons_at(
    sc: &Scenario,
    t_s: f64,
    ns: u64,
    latest: &BTreeMap<u32, (f64, [f64; 2])>,
    period_s: f64,
) -> SceneUpdate {
    let center: Vector2<f64> = sc.formation.trajectory.at(t_s).position_m;
    let desired: Vec<Vector3> = sc
        .slots_m
        .iter()
        .map(|s| Vector3 {
            x: center.x + s.x,
            y: center.y + s.y,
            z: 0.0,
        })
        .collect();
    let actual: Vec<Vector3> = latest
        .values()
        .filter(|(t, _)| t_s - t <= period_s + 1e-9)
        .map(|(_, p)| Vector3 {
            x: p[0],
            y: p[1],
            z: 0.0,
        })
        .collect();
    let entity = |id: &'static str, points: Vec<Vector3>, color: Color| SceneEntity {
        timestamp: Time::of_ns(ns),
        frame_id: WORLD,
        id,
        lifetime: Time { sec: 0, nsec: 0 },
        frame_locked: false,
        metadata: Vec::new(),
        arrows: [],
        cubes: [],
        spheres: [],
        cylinders: [],
        lines: [LinePrimitive {
            kind: LINE_LOOP,
            pose: Pose::IDENTITY,
            thickness: 2.0,
            scale_invariant: true,
            points,
            color,
            colors: [],
            indices: [],
        }],
        triangles: [],
        texts: [],
        models: [],
    };
    SceneUpdate {
        deletions: [],
        entities: vec![
            entity(
                "desired",
                desired,
                Color {
                    r: 0.6,
                    g: 0.6,
                    b: 0.6,
                    a: 1.0,
                },
            ),
            entity(
                "actual",
                actual,
                Color {
                    r: 0.12,
                    g: 0.47,
                    b: 0.71,
                    a: 1.0,
                },
            ),
        ],
    }
}

fn write_event(sink: &mut Producer, channel: u16, e: &Event) -> Result<()> {
    let ns = Time::ns(e.t_s);
    sink.put(
        channel,
        ns,
        &Log {
            timestamp: Time::of_ns(ns),
            level: Severity::of(&e.kind).foxglove_level(),
            message: event_words::line(e),
            name: event_words::source(e),
            file: "events.jsonl",
            line: 0,
        },
    )
}

/// The `shoal.run` metadata record and the scenario and summary as attachments.
fn write_metadata<W: Write + std::io::Seek>(
    sink: &mut Sink<W>,
    dir: &Path,
    sc: &Scenario,
    summary: &Summary,
) -> Result<()> {
    let status = summary.status.name().to_owned();
    let metadata: BTreeMap<String, String> = [
        ("scenario", sc.name.clone()),
        ("vehicles", sc.n().to_string()),
        ("dt_s", sc.dt_s.to_string()),
        ("duration_s", sc.duration_s.to_string()),
        ("control_period_s", sc.control_period_s().to_string()),
        ("status", status),
        ("faults", summary.faults.line()),
        ("shoal_version", env!("CARGO_PKG_VERSION").to_owned()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .collect();
    sink.writer
        .write_metadata(&mcap::records::Metadata {
            name: "shoal.run".into(),
            metadata,
        })
        .context("writing run.mcap's metadata")?;
    for (name, media_type) in [
        ("scenario.toml", "application/toml"),
        ("summary.json", "application/json"),
    ] {
        let path = dir.join(name);
        let data = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        sink.writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Owned(data),
            })
            .with_context(|| format!("attaching {name} to run.mcap"))?;
    }
    Ok(())
}
