//! `shoal check`: validate a scenario and show the formation it asks for.

use anyhow::Result;
use shoal_core::scenario::Scenario;
use std::fmt::Write as _;

/// Prints the derived formation of a scenario (slots, pairwise distances) to stdout.
pub fn check(path: &std::path::Path) -> Result<()> {
    let sc = Scenario::load(path)?;
    print!("{}", describe(&sc));
    Ok(())
}

/// The text `shoal check` prints.
pub fn describe(sc: &Scenario) -> String {
    let mut s = String::new();
    let n = sc.n();
    let _ = writeln!(s, "{}: OK: scenario `{}`", sc.source.display(), sc.name);
    let _ = writeln!(
        s,
        "  {n} vehicles, dt {} s, control period {} s, duration {} s ({} steps), jacobi {}, trajectory {}",
        sc.dt_s,
        sc.control_period_s(),
        sc.duration_s,
        sc.steps,
        format!("{:?}", sc.config.formation.jacobi).to_lowercase(),
        match sc.formation.trajectory {
            shoal_core::trajectory::Trajectory::Line { .. } => "line",
            shoal_core::trajectory::Trajectory::Sinusoid { .. } => "sinusoid",
        }
    );
    let _ = writeln!(s, "  desired Jacobi vectors rho_d (m):");
    for (k, r) in sc.formation.rho_d_m.iter().enumerate() {
        let _ = writeln!(s, "    rho_{}d = ({:.3}, {:.3})", k + 1, r.x, r.y);
    }
    let _ = writeln!(s, "  slots relative to the formation center (m):");
    for (i, d) in sc.slots_m.iter().enumerate() {
        let _ = writeln!(s, "    vehicle {:>3}: ({:>9.3}, {:>9.3})", i + 1, d.x, d.y);
    }
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            pairs.push((i + 1, j + 1, (sc.slots_m[i] - sc.slots_m[j]).norm()));
        }
    }
    if n <= 12 {
        let _ = writeln!(s, "  pairwise distances (m):");
        for (i, j, d) in &pairs {
            let _ = writeln!(s, "    {i:>3}-{j:<3} {d:>9.3}");
        }
    } else {
        let min = pairs.iter().map(|p| p.2).fold(f64::INFINITY, f64::min);
        let max = pairs.iter().map(|p| p.2).fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "  pairwise distances (m): {} pairs, min {min:.3}, max {max:.3}",
            pairs.len()
        );
    }
    if let Some(min) = pairs.iter().map(|p| p.2).reduce(f64::min) {
        if min < 1e-6 {
            let _ = writeln!(
                s,
                "  warning: two slots coincide (distance {min:.3e} m): vehicles would collide"
            );
        }
    }
    s
}
