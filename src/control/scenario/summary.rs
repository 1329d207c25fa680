//! The summary of a scenario run (summary.json): the events (changes of ω_ss, feed mass or
//! setpoint) and, around each, the velocities before and after, the errors against the target,
//! the reversal and settling times and the amplitudes the change excited.

use super::file::{Input, Scenario};
use super::run::{Record, ScenarioRun};
use serde::Serialize;

/// One event (a change of ω_ss, feed mass or setpoint) and what the run did around it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventSummary {
    pub kind: String,
    pub description: String,
    pub start: f64,
    pub end: f64,
    /// End of the segment the "after" values are measured at: the next event or the run's end.
    pub segment_end: f64,
    /// Mean feed velocity over the window before `start` and over the window ending at `segment_end` (m/s).
    pub velocity_before: f64,
    pub velocity_after: f64,
    pub target_before: Option<f64>,
    pub target_after: Option<f64>,
    pub error_before: Option<f64>,
    pub error_after: Option<f64>,
    pub omega_before: f64,
    pub omega_after: f64,
    pub reversed: bool,
    /// From `start` to the last sign change of the filtered average velocity (s).
    pub time_to_reverse: Option<f64>,
    /// From `start` until the filtered average stays within 10 % of the change of
    /// the mean velocity around `velocity_after` (s).
    pub time_to_90pct: Option<f64>,
    /// Steady amplitudes (half peak-to-peak over 0.1-s pieces, averaged) before the event, and
    /// the largest piece from `start` to `segment_end` (m).
    pub amp_x_before: f64,
    pub amp_y_before: f64,
    pub amp_x_peak_after_start: f64,
    pub amp_y_peak_after_start: f64,
    /// Steady amplitudes over the last window of the segment (m).
    pub amp_x_after: f64,
    pub amp_y_after: f64,
    /// Peak over the larger of the steady amplitudes before and after: above 1 means the change
    /// itself shook the machine more than either operating point does.
    pub amp_x_ratio: f64,
    pub amp_y_ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub name: String,
    pub description: String,
    pub mode: &'static str,
    pub law: Option<String>,
    pub duration: f64,
    pub warmup: f64,
    pub dt: f64,
    pub scheme: &'static str,
    pub contact: &'static str,
    pub drive: &'static str,
    pub steps: u64,
    pub wall_time_s: f64,
    pub diverged_at: Option<f64>,
    pub velocity_filter_tau: f64,
    pub summary_window: f64,
    /// Mean feed velocity over the first and the last summary window (m/s).
    pub velocity_first_window: f64,
    pub velocity_last_window: f64,
    /// Mean error m̂ − m of the foundation-force mass estimate over the last window (kg).
    pub force_estimate_error_last_window: f64,
    pub events: Vec<EventSummary>,
}

const AMP_PIECE: f64 = 0.1;

fn window<'a>(r: &'a [Record], from: f64, to: f64) -> impl Iterator<Item = &'a Record> + 'a {
    r.iter().filter(move |x| x.t > from && x.t <= to)
}

fn mean_of(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Half peak-to-peak of x and y in consecutive pieces of AMP_PIECE seconds over [from, to].
fn amplitude_pieces(r: &[Record], from: f64, to: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut a = from;
    while a + AMP_PIECE <= to + 1e-9 {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in window(r, a, a + AMP_PIECE) {
            x0 = x0.min(s.x);
            x1 = x1.max(s.x);
            y0 = y0.min(s.y);
            y1 = y1.max(s.y);
        }
        if x1 >= x0 {
            out.push((0.5 * (x1 - x0), 0.5 * (y1 - y0)));
        }
        a += AMP_PIECE;
    }
    out
}

/// Every change of the inputs, in time order: (kind, description, start, end).
pub fn events(sc: &Scenario) -> Vec<(String, String, f64, f64)> {
    let mut ev = Vec::new();
    if let Input::OpenLoop(s) = &sc.input {
        let mut from = s.initial;
        for c in &s.changes {
            let how = if c.over > 0.0 {
                format!("ramp over {} s", c.over)
            } else {
                "step".into()
            };
            ev.push((
                "omega".to_string(),
                format!("ω_ss {from} → {} rad/s, {how}", c.to),
                c.at,
                c.at + c.over,
            ));
            from = c.to;
        }
    }
    let mut from = sc.feed_mass.initial;
    for c in &sc.feed_mass.changes {
        ev.push((
            "feed-mass".to_string(),
            format!("feed mass {from} → {} kg, step", c.to),
            c.at,
            c.at,
        ));
        from = c.to;
    }
    if let Input::Controlled { config, .. } = &sc.input {
        for c in &config.setpoint_changes {
            let (d, v) = config.setpoint(c.at);
            ev.push((
                "setpoint".to_string(),
                format!("setpoint → {v} m/s to the {}", d.name()),
                c.at,
                c.at,
            ));
        }
    }
    ev.retain(|e| e.2 < sc.duration);
    ev.sort_by(|a, b| a.2.total_cmp(&b.2));
    ev
}

/// Summarise a run: each event's before/after velocities and errors, reversal times and peak amplitudes.
pub fn summarise(sc: &Scenario, run: &ScenarioRun, wall: f64) -> Summary {
    let r = &run.records;
    let w = sc.summary_window;
    let end_t = r.last().map(|x| x.t).unwrap_or(0.0);
    let ev = events(sc);
    let mut out = Vec::new();
    for (k, (kind, description, start, end)) in ev.iter().enumerate() {
        let seg_end = ev.get(k + 1).map(|e| e.2).unwrap_or(end_t).min(end_t);
        let before =
            mean_of(window(r, (start - w).max(0.0), *start).map(|x| x.feed_velocity_interval));
        let after =
            mean_of(window(r, (seg_end - w).max(*end), seg_end).map(|x| x.feed_velocity_interval));
        let omega_before = r
            .iter()
            .rev()
            .find(|x| x.t <= *start)
            .map(|x| x.omega_cmd)
            .unwrap_or(f64::NAN);
        let omega_after = r
            .iter()
            .rev()
            .find(|x| x.t <= seg_end)
            .map(|x| x.omega_cmd)
            .unwrap_or(f64::NAN);
        let tb = sc.target_at((start - 1e-9).max(0.0));
        let ta = sc.target_at(seg_end);
        let reversed = before.signum() != after.signum() && before.is_finite() && after.is_finite();
        let seg: Vec<&Record> = window(r, *start, seg_end).collect();
        let time_to_reverse = if reversed {
            let last_wrong = seg
                .iter()
                .rposition(|x| x.feed_velocity_avg.signum() != after.signum());
            match last_wrong {
                Some(i) if i + 1 < seg.len() => Some(seg[i + 1].t - start),
                Some(_) => None,
                None => Some(0.0),
            }
        } else {
            None
        };
        let band = 0.1 * (after - before).abs();
        let time_to_90pct = if band > 0.0 {
            match seg
                .iter()
                .rposition(|x| (x.feed_velocity_avg - after).abs() > band)
            {
                Some(i) if i + 1 < seg.len() => Some(seg[i + 1].t - start),
                Some(_) => None,
                None => Some(0.0),
            }
        } else {
            None
        };
        let pieces_before = amplitude_pieces(r, (start - w).max(0.0), *start);
        let pieces_after = amplitude_pieces(r, *start, seg_end);
        let ax_b = mean_of(pieces_before.iter().map(|p| p.0));
        let ay_b = mean_of(pieces_before.iter().map(|p| p.1));
        let ax_p = pieces_after.iter().map(|p| p.0).fold(f64::NAN, f64::max);
        let ay_p = pieces_after.iter().map(|p| p.1).fold(f64::NAN, f64::max);
        let pieces_end = amplitude_pieces(r, (seg_end - w).max(*end), seg_end);
        let ax_a = mean_of(pieces_end.iter().map(|p| p.0));
        let ay_a = mean_of(pieces_end.iter().map(|p| p.1));
        out.push(EventSummary {
            kind: kind.clone(),
            description: description.clone(),
            start: *start,
            end: *end,
            segment_end: seg_end,
            velocity_before: before,
            velocity_after: after,
            target_before: tb,
            target_after: ta,
            error_before: tb.map(|t| before - t),
            error_after: ta.map(|t| after - t),
            omega_before,
            omega_after,
            reversed,
            time_to_reverse,
            time_to_90pct,
            amp_x_before: ax_b,
            amp_y_before: ay_b,
            amp_x_peak_after_start: ax_p,
            amp_y_peak_after_start: ay_p,
            amp_x_after: ax_a,
            amp_y_after: ay_a,
            amp_x_ratio: ax_p / ax_b.max(ax_a),
            amp_y_ratio: ay_p / ay_b.max(ay_a),
        });
    }
    let (mode, law) = match &sc.input {
        Input::OpenLoop(_) => ("open-loop", None),
        Input::Controlled { law_path, .. } => {
            ("feed-forward", Some(law_path.display().to_string()))
        }
    };
    Summary {
        name: sc.name.clone(),
        description: sc.description.clone(),
        mode,
        law,
        duration: sc.duration,
        warmup: sc.warmup,
        dt: sc.dt,
        scheme: sc.scheme.name(),
        contact: sc.params.feed.contact.name(),
        drive: sc.params.motor.drive.name(),
        steps: run.steps,
        wall_time_s: wall,
        diverged_at: run.diverged_at,
        velocity_filter_tau: sc.velocity_filter_tau,
        summary_window: w,
        velocity_first_window: mean_of(window(r, 0.0, w).map(|x| x.feed_velocity_interval)),
        velocity_last_window: mean_of(
            window(r, end_t - w, end_t).map(|x| x.feed_velocity_interval),
        ),
        force_estimate_error_last_window: mean_of(
            window(r, end_t - w, end_t).map(|x| x.mass_from_force - x.mass_true),
        ),
        events: out,
    }
}
