//! Where the camera is and how it points at any instant: a legged robot's trot (forward walk,
//! vertical bob, lateral sway, roll, pitch and yaw at the gait's frequencies, plus broadband
//! jitter) that settles into a small stance sway when the robot pauses.
//!
//! Frames: the pipe's x right, y up, z along the axis (0 = entrance). The camera's own axes are
//! x right, y up, z forward (its optical axis).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::noise::splitmix64;

/// The walking camera's motion. No public source gives a legged robot's camera angular rates,
/// gait frequency or bob (`../shared/reference/simulator-physics.md` §1): every amplitude here
/// is an assumption, to be swept by the experiments rather than trusted.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GaitConfig {
    /// Off: the camera slides along the axis without turning (rays fixed for the mission).
    pub enabled: bool,
    /// Stride frequency of the trot, Hz (Spot's custom-gait notes suggest a cycle of about
    /// 0.6 s). Roll, yaw and sway come at it, bob and pitch at twice it (two diagonal stances
    /// per stride).
    pub frequency_hz: f32,
    /// Vertical bob amplitude, metres.
    pub bob_m: f32,
    /// Lateral sway amplitude, metres.
    pub sway_m: f32,
    /// Roll, pitch and yaw amplitudes, degrees.
    pub roll_deg: f32,
    pub pitch_deg: f32,
    pub yaw_deg: f32,
    /// RMS angular rate of broadband jitter (footfalls, servo noise) about each axis, °/s,
    /// spread over 4–20 Hz.
    pub jitter_rate_deg_s: f32,
    /// Amplitude of the slow sway of a standing robot (0.5 Hz), degrees.
    pub stance_sway_deg: f32,
    /// Time constant of starting and stopping: gait amplitude and speed follow the walk/pause
    /// commands with this lag, milliseconds.
    pub settle_ms: f32,
}

impl Default for GaitConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            frequency_hz: 1.7,
            bob_m: 0.01,
            sway_m: 0.005,
            roll_deg: 1.5,
            pitch_deg: 1.0,
            yaw_deg: 1.0,
            jitter_rate_deg_s: 2.0,
            stance_sway_deg: 0.1,
            settle_ms: 300.0,
        }
    }
}

const JITTER_TONES: usize = 8;
const STANCE_SWAY_HZ: f64 = 0.5;

/// A camera pose in the pipe's frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Camera centre: x right of the axis, y above it, z along it, metres.
    pub position_m: [f64; 3],
    /// Columns: the camera's right, up and forward axes in the pipe's frame.
    pub axes: [[f64; 3]; 3],
}

impl Pose {
    /// Orientation as a unit quaternion (w, x, y, z) rotating camera axes into the pipe's frame.
    pub fn quaternion(&self) -> [f64; 4] {
        let [r, u, f] = self.axes;
        // Rotation matrix m[row][column] with the axes as columns.
        let m = [[r[0], u[0], f[0]], [r[1], u[1], f[1]], [r[2], u[2], f[2]]];
        let trace = m[0][0] + m[1][1] + m[2][2];
        let q = if trace > 0.0 {
            let s = (trace + 1.0).sqrt() * 2.0;
            [
                0.25 * s,
                (m[2][1] - m[1][2]) / s,
                (m[0][2] - m[2][0]) / s,
                (m[1][0] - m[0][1]) / s,
            ]
        } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
            let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
            [
                (m[2][1] - m[1][2]) / s,
                0.25 * s,
                (m[0][1] + m[1][0]) / s,
                (m[0][2] + m[2][0]) / s,
            ]
        } else if m[1][1] > m[2][2] {
            let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
            [
                (m[0][2] - m[2][0]) / s,
                (m[0][1] + m[1][0]) / s,
                0.25 * s,
                (m[1][2] + m[2][1]) / s,
            ]
        } else {
            let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
            [
                (m[1][0] - m[0][1]) / s,
                (m[0][2] + m[2][0]) / s,
                (m[1][2] + m[2][1]) / s,
                0.25 * s,
            ]
        };
        // One sign for a rotation: w ≥ 0.
        if q[0] < 0.0 {
            q.map(|v| -v)
        } else {
            q
        }
    }
}

/// The robot's gait: a pure function of time and of when it was told to walk or stand.
#[derive(Debug, Clone)]
pub struct Gait {
    config: GaitConfig,
    /// Camera centre at rest relative to the axis (x, y) and its downward tilt, radians.
    rest_xy_m: [f64; 2],
    pitch_down_rad: f64,
    speed_m_s: f64,
    /// Per axis (roll, pitch, yaw): (angular frequency rad/s, amplitude rad, phase rad).
    jitter: [[(f64, f64, f64); JITTER_TONES]; 3],
    /// Walking level (0 standing … 1 walking) and position at `since_s`, and the level it is
    /// heading for.
    level_at: f64,
    z_at_m: f64,
    since_s: f64,
    target: f64,
}

impl Gait {
    pub fn new(
        config: GaitConfig,
        rest_xy_m: [f64; 2],
        pitch_down_rad: f64,
        speed_m_s: f64,
        start_z_m: f64,
        seed: u64,
    ) -> Gait {
        let mut bits = splitmix64(seed ^ 0x6A17);
        let mut uniform = || {
            bits = splitmix64(bits);
            (bits >> 11) as f64 / (1u64 << 53) as f64
        };
        let rate_rms = (config.jitter_rate_deg_s as f64).to_radians();
        let jitter = std::array::from_fn(|_| {
            std::array::from_fn(|_| {
                let omega = std::f64::consts::TAU * (4.0 + 16.0 * uniform());
                // Each tone's rate amplitude A·ω contributes (A·ω)²/2 to the mean square.
                let amplitude = rate_rms * (2.0 / JITTER_TONES as f64).sqrt() / omega;
                (omega, amplitude, std::f64::consts::TAU * uniform())
            })
        });
        Gait {
            config,
            rest_xy_m,
            pitch_down_rad,
            speed_m_s,
            jitter,
            level_at: 1.0,
            z_at_m: start_z_m,
            since_s: 0.0,
            target: 1.0,
        }
    }

    pub fn config(&self) -> &GaitConfig {
        &self.config
    }

    fn settle_s(&self) -> f64 {
        (self.config.settle_ms as f64 / 1000.0).max(1e-6)
    }

    /// Walking level at `t_s` (≥ the last command): first-order approach to the target.
    pub fn level(&self, t_s: f64) -> f64 {
        let dt = (t_s - self.since_s).max(0.0);
        self.target + (self.level_at - self.target) * (-dt / self.settle_s()).exp()
    }

    /// Distance along the axis at `t_s`: the integral of level × speed.
    pub fn z_m(&self, t_s: f64) -> f64 {
        let dt = (t_s - self.since_s).max(0.0);
        let tau = self.settle_s();
        self.z_at_m
            + self.speed_m_s
                * (self.target * dt
                    + (self.level_at - self.target) * tau * (1.0 - (-dt / tau).exp()))
    }

    /// From `t_s` on the robot heads for walking (or standing).
    pub fn command(&mut self, walking: bool, t_s: f64) {
        let (level, z) = (self.level(t_s), self.z_m(t_s));
        self.level_at = level;
        self.z_at_m = z;
        self.since_s = t_s.max(self.since_s);
        self.target = if walking { 1.0 } else { 0.0 };
    }

    /// Moves the robot to `z_m` at `t_s`, keeping its walking level.
    pub fn place(&mut self, z_m: f64, t_s: f64) {
        self.level_at = self.level(t_s);
        self.since_s = t_s.max(self.since_s);
        self.z_at_m = z_m;
    }

    pub fn walking(&self) -> bool {
        self.target > 0.5
    }

    /// Roll, pitch (positive: nose up) and yaw offsets from the rest attitude, and the bob and
    /// sway offsets of the centre, at `t_s`.
    fn offsets(&self, t_s: f64) -> ([f64; 3], [f64; 2]) {
        let c = &self.config;
        if !c.enabled {
            return ([0.0; 3], [0.0; 2]);
        }
        let level = self.level(t_s);
        let stride = std::f64::consts::TAU * c.frequency_hz as f64 * t_s;
        let sway = (c.stance_sway_deg as f64).to_radians()
            * (std::f64::consts::TAU * STANCE_SWAY_HZ * t_s).sin();
        let mut angles = [
            level * (c.roll_deg as f64).to_radians() * stride.sin() + sway,
            level * (c.pitch_deg as f64).to_radians() * (2.0 * stride + 0.6).sin() + 0.5 * sway,
            level * (c.yaw_deg as f64).to_radians() * (stride + 1.3).sin(),
        ];
        for (angle, tones) in angles.iter_mut().zip(&self.jitter) {
            *angle += level
                * tones
                    .iter()
                    .map(|&(omega, amplitude, phase)| amplitude * (omega * t_s + phase).sin())
                    .sum::<f64>();
        }
        let offset = [
            level * c.sway_m as f64 * (stride + 0.4).sin(),
            level * c.bob_m as f64 * (2.0 * stride).sin(),
        ];
        (angles, offset)
    }

    /// The camera's pose at `t_s`.
    pub fn pose(&self, t_s: f64) -> Pose {
        let ([roll, pitch, yaw], [dx, dy]) = self.offsets(t_s);
        // Camera axes: roll about the optical axis, then the downward tilt less the pitch about
        // the right axis, then yaw about the pipe's vertical.
        let rotate = |v: [f64; 3]| {
            let (sr, cr) = roll.sin_cos();
            let v = [cr * v[0] - sr * v[1], sr * v[0] + cr * v[1], v[2]];
            let (st, ct) = (self.pitch_down_rad - pitch).sin_cos();
            let v = [v[0], ct * v[1] - st * v[2], st * v[1] + ct * v[2]];
            let (sy, cy) = yaw.sin_cos();
            [cy * v[0] + sy * v[2], v[1], -sy * v[0] + cy * v[2]]
        };
        Pose {
            position_m: [
                self.rest_xy_m[0] + dx,
                self.rest_xy_m[1] + dy,
                self.z_m(t_s),
            ],
            axes: [
                rotate([1.0, 0.0, 0.0]),
                rotate([0.0, 1.0, 0.0]),
                rotate([0.0, 0.0, 1.0]),
            ],
        }
    }

    /// Angular velocity at `t_s` in the camera's frame (what a gyro on it reads), rad/s: the
    /// axial vector of Rᵀ·dR/dt, by central differences.
    pub fn angular_rate_rad_s(&self, t_s: f64) -> [f64; 3] {
        let h = 1e-4;
        let (before, after, now) = (self.pose(t_s - h), self.pose(t_s + h), self.pose(t_s));
        // W[i][j] = axis_i · d(axis_j)/dt
        let w = |i: usize, j: usize| {
            (0..3)
                .map(|k| now.axes[i][k] * (after.axes[j][k] - before.axes[j][k]) / (2.0 * h))
                .sum::<f64>()
        };
        [
            0.5 * (w(2, 1) - w(1, 2)),
            0.5 * (w(0, 2) - w(2, 0)),
            0.5 * (w(1, 0) - w(0, 1)),
        ]
    }

    /// Linear velocity of the camera centre at `t_s` in the camera's frame (what odometry
    /// rotated into the camera reports), m/s, by central differences.
    pub fn velocity_m_s(&self, t_s: f64) -> [f64; 3] {
        let h = 1e-4;
        let (before, after, now) = (self.pose(t_s - h), self.pose(t_s + h), self.pose(t_s));
        let world: [f64; 3] =
            std::array::from_fn(|k| (after.position_m[k] - before.position_m[k]) / (2.0 * h));
        std::array::from_fn(|i| (0..3).map(|k| now.axes[i][k] * world[k]).sum())
    }
}

/// The angle of the rotation from one pose's orientation to another's, radians.
pub fn angle_between(a: &Pose, b: &Pose) -> f64 {
    // From the trace of Rₐᵀ R_b.
    let trace: f64 = (0..3)
        .map(|i| (0..3).map(|k| a.axes[i][k] * b.axes[i][k]).sum::<f64>())
        .sum();
    ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gait(config: GaitConfig) -> Gait {
        Gait::new(config, [0.0, -0.15], 8f64.to_radians(), 0.4, 0.0, 7)
    }

    #[test]
    fn the_reported_rate_integrates_to_the_reported_attitude() {
        let g = gait(GaitConfig::default());
        let dt = 1.0 / 300.0;
        for step in 0..300 {
            let t = 1.0 + step as f64 * dt;
            let (a, b) = (g.pose(t), g.pose(t + dt));
            let rate = g.angular_rate_rad_s(t + dt / 2.0);
            let norm = rate.iter().map(|v| v * v).sum::<f64>().sqrt();
            let moved = angle_between(&a, &b) / dt;
            assert!(
                (moved - norm).abs() < 0.01 * norm.max(0.05),
                "{moved} vs {norm}"
            );
        }
    }

    #[test]
    fn a_walking_camera_turns_at_tens_of_degrees_per_second_and_a_standing_one_barely() {
        let mut g = gait(GaitConfig::default());
        let rms = |g: &Gait, from: f64| {
            let n = 600;
            let sum: f64 = (0..n)
                .map(|i| {
                    let r = g.angular_rate_rad_s(from + i as f64 / 300.0);
                    r.iter().map(|v| v * v).sum::<f64>()
                })
                .sum();
            (sum / n as f64).sqrt().to_degrees()
        };
        let walking = rms(&g, 1.0);
        assert!((8.0..40.0).contains(&walking), "{walking} °/s");
        g.command(false, 3.0);
        let standing = rms(&g, 6.0);
        assert!(standing < 0.5, "{standing} °/s");
        let z = g.z_m(6.0);
        assert!(
            (g.z_m(8.0) - z).abs() < 1e-4,
            "a standing robot crept forward"
        );
        g.command(true, 8.0);
        assert!(g.z_m(12.0) - g.z_m(10.0) > 0.79 && g.z_m(12.0) - g.z_m(10.0) < 0.81);
    }

    #[test]
    fn quaternions_are_unit_and_match_the_axes() {
        let g = gait(GaitConfig::default());
        for t in [0.0, 0.37, 1.9] {
            let pose = g.pose(t);
            let [w, x, y, z] = pose.quaternion();
            assert!(((w * w + x * x + y * y + z * z) - 1.0).abs() < 1e-12);
            // The forward axis from the quaternion: R·(0, 0, 1).
            let forward = [
                2.0 * (x * z + w * y),
                2.0 * (y * z - w * x),
                1.0 - 2.0 * (x * x + y * y),
            ];
            for (from_quaternion, axis) in forward.iter().zip(pose.axes[2]) {
                assert!((from_quaternion - axis).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn without_the_gait_the_camera_only_slides() {
        let g = gait(GaitConfig {
            enabled: false,
            ..GaitConfig::default()
        });
        let (a, b) = (g.pose(1.0), g.pose(1.5));
        assert_eq!(a.axes, b.axes);
        assert!((b.position_m[2] - a.position_m[2] - 0.2).abs() < 1e-9);
        assert_eq!(g.angular_rate_rad_s(1.2), [0.0; 3]);
    }

    #[test]
    fn the_reported_velocity_is_the_walk_seen_from_the_camera() {
        let g = gait(GaitConfig::default());
        let pose = g.pose(2.0);
        let v = g.velocity_m_s(2.0);
        let speed = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        // 0.4 m/s forward, plus the bob and sway's few cm/s.
        assert!((speed - 0.4).abs() < 0.08, "{speed}");
        // Mostly along the optical axis, which points 8° down from the pipe's axis (cos 8° = 0.99),
        // less the bob's and sway's share.
        assert!(v[2] / speed > 0.9, "{v:?}");
        let world_z: f64 = (0..3).map(|i| pose.axes[i][2] * v[i]).sum();
        assert!((world_z - 0.4).abs() < 1e-6, "{world_z}");
        let mut standing = gait(GaitConfig::default());
        standing.command(false, 1.0);
        let v = standing.velocity_m_s(3.0);
        assert!(v.iter().all(|x| x.abs() < 1e-3), "{v:?}");
    }
}
