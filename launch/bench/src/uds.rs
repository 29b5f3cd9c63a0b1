//! The Unix-domain-socket baseline: the same lockstep exchange as Shoal's iceoryx2 path, over
//! `SOCK_DGRAM` sockets in the abstract namespace (nothing on disk to clean up).
//!
//! Per tick k every vehicle process sends its [`VehicleStateMsg`] (its 104 bytes as they are in
//! memory) to the coordinator's socket and blocks in `recv` for its command; the coordinator
//! blocks in `recv` until it holds the N states of tick k, runs the same
//! `FormationController::step`, appends its binary formation record (as the real coordinator
//! does), and sends each vehicle its 16-byte command (u1, u2). Each vehicle then runs
//! `VehicleCore::control`, appends its binary trajectory record (as the real vehicle does) and
//! integrates. Every blocking `recv` has a timeout.

use crate::options::BenchChildArgs;
use anyhow::{bail, Context, Result};
use nalgebra::Vector2;
use shoal_core::record;
use shoal_core::scenario::Scenario;
use shoal_core::vehicle::VehicleCore;
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::protocol::{VehicleStateMsg, PROTOCOL_VERSION};
use shoal_ipc::rowfile::RowFile;
use shoal_supervise::floor::TickLoop;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

/// Time allowed for the first tick (every vehicle process is still being spawned).
const FIRST_TICK_TIMEOUT: Duration = Duration::from_secs(60);
/// Time allowed for any later tick.
const TICK_TIMEOUT: Duration = Duration::from_secs(5);

const STATE_BYTES: usize = std::mem::size_of::<VehicleStateMsg>();

fn addr(base: &str, who: &str) -> Result<SocketAddr> {
    SocketAddr::from_abstract_name(format!("{base}-{who}").as_bytes())
        .with_context(|| format!("abstract socket name {base}-{who}"))
}

fn state_bytes(msg: &VehicleStateMsg) -> &[u8] {
    bytemuck::bytes_of(msg)
}

fn decode_state(buf: &[u8], n: usize) -> Result<VehicleStateMsg> {
    if buf.len() != STATE_BYTES {
        bail!(
            "state datagram of {} bytes, expected {STATE_BYTES}",
            buf.len()
        );
    }
    let msg: VehicleStateMsg = bytemuck::pod_read_unaligned(buf);
    if msg.protocol_version != PROTOCOL_VERSION
        || msg.vehicle_id == 0
        || msg.vehicle_id as usize > n
    {
        bail!(
            "bad state datagram (protocol {}, vehicle {})",
            msg.protocol_version,
            msg.vehicle_id
        );
    }
    Ok(msg)
}

fn load(args: &BenchChildArgs) -> Result<Scenario> {
    let path = args.scenario.as_deref().context("--scenario is required")?;
    Scenario::load(path).with_context(|| format!("loading {}", path.display()))
}

/// The coordinator process of the UDS baseline.
pub fn coordinator(args: &BenchChildArgs) -> Result<TickLoop> {
    let sc = load(args)?;
    let n = sc.n();
    let base = args.socket.as_deref().context("--socket is required")?;
    let sock =
        UnixDatagram::bind_addr(&addr(base, "c")?).context("binding the coordinator socket")?;
    let vehicles: Vec<SocketAddr> = (1..=n)
        .map(|i| addr(base, &format!("v{i}")))
        .collect::<Result<_>>()?;
    let rows_path = args.rows.as_deref().context("--rows is required")?;
    // As the real coordinator: binary formation records, room for the whole run before it.
    let layout = record::FormationRecord::new(n);
    let mut rows = RowFile::create_records(rows_path)
        .with_context(|| format!("creating {}", rows_path.display()))?;
    let ticks = usize::try_from(sc.steps + 1).unwrap_or(usize::MAX);
    rows.reserve(ticks.saturating_mul(layout.bytes()))
        .with_context(|| format!("reserving room in {}", rows_path.display()))?;
    shoal_ipc::control::announce(&shoal_ipc::control::FromChild::Ready);

    let mut hist = histogram().context("creating a latency histogram")?;
    let mut held: Vec<Option<VehicleStateMsg>> = vec![None; n];
    let mut positions = Vec::with_capacity(n);
    let mut velocities = Vec::with_capacity(n);
    let mut rec = Vec::with_capacity(layout.bytes());
    let mut buf = [0u8; 256];
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    sock.set_read_timeout(Some(FIRST_TICK_TIMEOUT))
        .context("setting a receive timeout")?;
    for k in 0..=sc.steps {
        held.iter_mut().for_each(|h| *h = None);
        let mut got = 0;
        while got < n {
            let len = match sock.recv(&mut buf) {
                Ok(len) => len,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    bail!("tick {k}: only {got} of {n} states arrived in time")
                }
                Err(e) => return Err(e).context("receiving a state"),
            };
            let msg = decode_state(&buf[..len], n)?;
            let slot = &mut held[msg.vehicle_id as usize - 1];
            if msg.seq == k && slot.is_none() {
                *slot = Some(msg);
                got += 1;
            }
        }
        positions.clear();
        velocities.clear();
        for m in held.iter().flatten() {
            let s = m.state();
            positions.push(s.position_m());
            velocities.push(s.world_velocity_mps());
        }
        let t_s = sc.time_s(k);
        let step = sc.formation.step(t_s, &positions, &velocities);
        rec.clear();
        layout.push(&mut rec, t_s, &step);
        rows.append_committed(&rec)
            .context("writing formation rows")?;
        // A tick ends when its commands go out, read before the sends (which wake the
        // vehicles: on one CPU they run inside them; after the last tick, their exit), as in
        // Shoal's coordinator.
        let now = Instant::now();
        for (u, to) in step.commands_mps2.iter().zip(&vehicles) {
            let mut cmd = [0u8; 16];
            cmd[..8].copy_from_slice(&u.x.to_le_bytes());
            cmd[8..].copy_from_slice(&u.y.to_le_bytes());
            sock.send_to_addr(&cmd, to).context("sending a command")?;
        }
        match first {
            None => {
                first = Some(now);
                sock.set_read_timeout(Some(TICK_TIMEOUT))
                    .context("setting a receive timeout")?;
            }
            Some(_) => {
                let _ = hist.record((now - last).as_nanos().max(1) as u64);
            }
        }
        last = now;
    }
    let wall_s = first.map_or(0.0, |f| (last - f).as_secs_f64());
    Ok(TickLoop {
        ticks: sc.steps,
        loop_wall_s: wall_s,
        tick_us: Percentiles::from_ns(&hist),
    })
}

/// A vehicle process of the UDS baseline.
pub fn vehicle(args: &BenchChildArgs) -> Result<()> {
    let sc = load(args)?;
    let id = args.id;
    let spec = sc
        .vehicles
        .get((id as usize).wrapping_sub(1))
        .with_context(|| format!("no vehicle {id} in the scenario"))?;
    let mut core = VehicleCore::new(spec);
    let base = args.socket.as_deref().context("--socket is required")?;
    let sock = UnixDatagram::bind_addr(&addr(base, &format!("v{id}"))?)
        .context("binding the vehicle socket")?;
    sock.connect_addr(&addr(base, "c")?)
        .context("connecting to the coordinator socket")?;
    sock.set_read_timeout(Some(FIRST_TICK_TIMEOUT))
        .context("setting a receive timeout")?;
    let rows_path = args.rows.as_deref().context("--rows is required")?;
    let mut rows = RowFile::create_records(rows_path)
        .with_context(|| format!("creating {}", rows_path.display()))?;
    rows.reserve(record::trajectory_bytes(sc.steps + 1))
        .with_context(|| format!("reserving room in {}", rows_path.display()))?;
    let mut buf = [0u8; 64];
    for k in 0..=sc.steps {
        let t_s = sc.time_s(k);
        let msg = VehicleStateMsg::new(id, k, t_s, 0, &core.state);
        sock.send(state_bytes(&msg)).context("sending the state")?;
        let len = match sock.recv(&mut buf) {
            Ok(len) => len,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                bail!("vehicle {id}: no command for tick {k} in time")
            }
            Err(e) => return Err(e).context("receiving a command"),
        };
        if len != 16 {
            bail!("vehicle {id}: command datagram of {len} bytes, expected 16");
        }
        if k == 0 {
            sock.set_read_timeout(Some(TICK_TIMEOUT))
                .context("setting a receive timeout")?;
        }
        let word = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&buf[i..i + 8]);
            f64::from_le_bytes(b)
        };
        let command = Vector2::new(word(0), word(8));
        let current = core.sense_current(k);
        let out = core.control(command);
        let row = record::TrajectoryRecord::new(t_s, id, &core.state, &out, command, current);
        rows.append_record(&row)
            .context("writing trajectory rows")?;
        if k < sc.steps {
            core.advance(&out.inputs, sc.dt_s);
        }
    }
    Ok(())
}
