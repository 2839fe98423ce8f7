//! The two fits `pegctl identify` makes from what it recorded: the axial stiffness from
//! a slow press (force against position, least squares), and the command-to-force delay
//! and servo bandwidth from a small step (a delay and a critically damped second order,
//! the loop the delay check models, fitted to the force's response).

/// A straight line through force against pressed depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessFit {
    /// The slope over every point, N/m.
    pub stiffness: f64,
    /// The slopes over the lower and the upper half of the force range, smaller first:
    /// how far the contact is from a linear spring, N/m.
    pub range: [f64; 2],
    /// The rms of the residuals of the whole fit, N.
    pub rms: f64,
    /// Points fitted.
    pub points: usize,
}

/// Why a fit could not be made.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few points, or no spread in position.
    #[error("{what}: {points} usable points (at least {needed} needed); {hint}")]
    TooFew {
        /// Which fit.
        what: &'static str,
        /// How many there were.
        points: usize,
        /// How many it needs.
        needed: usize,
        /// What to change.
        hint: &'static str,
    },
    /// A value is not finite.
    #[error("{what}: a recorded value is not finite")]
    NotFinite {
        /// Which fit.
        what: &'static str,
    },
}

/// The slope and intercept of `y` on `x` by least squares, and the rms residual;
/// `None` when `x` has no spread.
fn line(points: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxx, sxy) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
    });
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ss: f64 = points
        .iter()
        .map(|(x, y)| (y - intercept - slope * x).powi(2))
        .sum();
    Some((slope, intercept, (ss / n).sqrt()))
}

/// Fits force (N) against pressed depth (m), `points` as `(depth, force)`, over those
/// with force between `lo` and `hi` N (the contact's onset and the stop left out).
pub fn stiffness(points: &[(f64, f64)], lo: f64, hi: f64) -> Result<StiffnessFit, FitError> {
    const WHAT: &str = "stiffness";
    if points
        .iter()
        .any(|(x, y)| !(x.is_finite() && y.is_finite()))
    {
        return Err(FitError::NotFinite { what: WHAT });
    }
    let used: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(_, f)| (lo..=hi).contains(f))
        .collect();
    let too_few = FitError::TooFew {
        what: WHAT,
        points: used.len(),
        needed: 6,
        hint: "slow the press (identify.press_speed_mm_s) or raise identify.force_limit_n",
    };
    if used.len() < 6 {
        return Err(too_few);
    }
    let (stiffness, _, rms) = line(&used).ok_or(too_few)?;
    let middle = (lo + hi) / 2.0;
    let (lower, upper): (Vec<_>, Vec<_>) = used.iter().partition(|(_, f)| *f < middle);
    let half = |h: &[(f64, f64)]| {
        (h.len() >= 3)
            .then(|| line(h))
            .flatten()
            .map_or(stiffness, |(k, _, _)| k)
    };
    let (a, b) = (half(&lower), half(&upper));
    Ok(StiffnessFit {
        stiffness,
        range: [a.min(b), a.max(b)],
        rms,
        points: used.len(),
    })
}

/// The delay and servo that best explain a force response to commanded positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayFit {
    /// From sending a setpoint to the servo's target reaching it, s: the target moves
    /// linearly between setpoints, reaching the one sent at `t` at `t + command_delay`.
    pub command_delay: f64,
    /// Whether the robot holds each setpoint until the next (a staircase) rather than
    /// moving linearly between them: whichever fits better. A held setpoint reached
    /// at `t` is the same, to the check, as a line reaching it at `t + T/2`, and
    /// `command_delay` is given that way.
    pub held: bool,
    /// The servo's bandwidth as a critically damped second order `ω²/(s + ω)²`,
    /// `ω = 2π f`, Hz.
    pub bandwidth_hz: f64,
    /// Force per metre of commanded depth through the fit, N/m.
    pub gain: f64,
    /// rms of the residuals, N.
    pub rms: f64,
}

/// Bandwidths searched, Hz (log-spaced): above a cycle's Nyquist rate a servo and a
/// delay are not told apart.
const BANDWIDTH_HZ: (f64, f64) = (1.0, 100.0);
/// Delays searched, s.
const MAX_DELAY: f64 = 0.5;

/// Fits the response of `forces[j]` (N, read at `j·cycle`) to `commands[j]` (the
/// depth, m, sent at `j·cycle` right after that reading): `F_j = F_0 + g·y(j·cycle)`,
/// `y` the servo's output for the target delayed by the command delay. The robot must
/// be at rest at `commands[0]` before the first sample.
pub fn delay(cycle: f64, commands: &[f64], forces: &[f64]) -> Result<DelayFit, FitError> {
    const WHAT: &str = "delay";
    if !cycle.is_finite() || commands.iter().chain(forces).any(|x| !x.is_finite()) {
        return Err(FitError::NotFinite { what: WHAT });
    }
    let n = commands.len().min(forces.len());
    let spread = commands
        .iter()
        .fold(0.0f64, |m, c| m.max((c - commands[0]).abs()));
    if n < 10 || spread <= 0.0 || cycle <= 0.0 {
        return Err(FitError::TooFew {
            what: WHAT,
            points: n,
            needed: 10,
            hint: "the step must move and be held for several cycles (identify.dwell_s)",
        });
    }
    let (commands, forces) = (&commands[..n], &forces[..n]);
    // The servo's response to the target without the delay, on a grid of `h`, once per
    // bandwidth; a delay then only shifts where it is read.
    const PER_CYCLE: usize = 16;
    let h = cycle / PER_CYCLE as f64;
    // The target without the delay: through `commands[k]` at `kT`, linearly or held
    // from `kT` to `(k + 1)T` (shifted by T/2 so both have the same mean delay).
    let target = |held: bool, t: f64| {
        let k = if held { t / cycle + 0.5 } else { t / cycle };
        if k <= 0.0 {
            return commands[0];
        }
        let i = k.floor() as usize;
        if i + 1 >= n {
            return commands[n - 1];
        }
        let f = if held { 0.0 } else { k - i as f64 };
        commands[i] + f * (commands[i + 1] - commands[i])
    };
    let steps = n * PER_CYCLE;
    let evaluate = |held: bool, omega: f64, delay: f64, response: &[f64]| {
        let at = |t: f64| {
            let k = (t / h).max(0.0);
            let i = (k.floor() as usize).min(steps - 1);
            let f = (k - i as f64).min(1.0);
            response[i] + f * (response[i + 1] - response[i])
        };
        let points: Vec<(f64, f64)> = (0..n)
            .map(|j| (at(j as f64 * cycle - delay), forces[j]))
            .collect();
        line(&points).map(|(gain, _, rms)| DelayFit {
            command_delay: delay,
            held,
            bandwidth_hz: omega / std::f64::consts::TAU,
            gain,
            rms,
        })
    };
    let response = |held: bool, omega: f64| servo_response(omega, h, steps, &|t| target(held, t));
    let better = |best: Option<DelayFit>, fit: Option<DelayFit>| match (best, fit) {
        (Some(b), Some(f)) if f.rms < b.rms => Some(f),
        (None, f) => f,
        (b, _) => b,
    };
    let delays = |from: f64, to: f64, step: f64| {
        let count = ((to - from) / step).ceil().max(0.0) as usize;
        (0..=count).map(move |i| (from + i as f64 * step).clamp(0.0, MAX_DELAY))
    };
    // Coarse: 48 bandwidths × delays at a quarter cycle.
    let (lo, hi) = (BANDWIDTH_HZ.0.ln(), BANDWIDTH_HZ.1.ln());
    let mut best = None;
    for held in [false, true] {
        for i in 0..48 {
            let omega = std::f64::consts::TAU * (lo + (hi - lo) * i as f64 / 47.0).exp();
            let r = response(held, omega);
            for d in delays(0.0, MAX_DELAY, cycle / 4.0) {
                best = better(best, evaluate(held, omega, d, &r));
            }
        }
    }
    // Fine: around the coarse best, bandwidth ±10 % in 1 % steps, delay ±half a cycle
    // in 1/64 of one.
    let coarse = best.ok_or(FitError::TooFew {
        what: WHAT,
        points: n,
        needed: 10,
        hint: "no fit: the force did not follow the step",
    })?;
    for i in -10..=10 {
        let hz = (coarse.bandwidth_hz * (1.0 + 0.01 * f64::from(i)))
            .clamp(BANDWIDTH_HZ.0, BANDWIDTH_HZ.1);
        let omega = std::f64::consts::TAU * hz;
        let r = response(coarse.held, omega);
        let c = coarse.command_delay;
        for d in delays(c - cycle / 2.0, c + cycle / 2.0, cycle / 64.0) {
            best = better(best, evaluate(coarse.held, omega, d, &r));
        }
    }
    best.ok_or(FitError::NotFinite { what: WHAT })
}

/// `y` on `0, h, …, steps·h` for `ÿ = ω²(u − y) − 2ω ẏ` from rest at `u(0)` (RK4).
fn servo_response(omega: f64, h: f64, steps: usize, u: &dyn Fn(f64) -> f64) -> Vec<f64> {
    let mut y = [u(0.0), 0.0];
    let f = |t: f64, y: [f64; 2]| [y[1], omega * omega * (u(t) - y[0]) - 2.0 * omega * y[1]];
    let mut out = Vec::with_capacity(steps + 1);
    out.push(y[0]);
    for i in 0..steps {
        let t = i as f64 * h;
        let k1 = f(t, y);
        let k2 = f(
            t + h / 2.0,
            [y[0] + h / 2.0 * k1[0], y[1] + h / 2.0 * k1[1]],
        );
        let k3 = f(
            t + h / 2.0,
            [y[0] + h / 2.0 * k2[0], y[1] + h / 2.0 * k2[1]],
        );
        let k4 = f(t + h, [y[0] + h * k3[0], y[1] + h * k3[1]]);
        for j in 0..2 {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        out.push(y[0]);
    }
    out
}
