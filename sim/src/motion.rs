//! The body trajectory (sums of sines, with vibration in flight) and the IMU model.
//!
//! Frames: world z up, metres; body x forward, y left, z up (the IMU frame is the body frame).
//! Rotations map body coordinates to world coordinates (`p_world = R p_body + p`).

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::rng::SplitMix64;

/// Gravity, world frame, m/s².
pub(crate) const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// `sum a sin(w t + phi)`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Sines(Vec<[f64; 3]>);

impl Sines {
    /// `terms` sines with amplitudes in `amp` and angular frequencies in `omega` (rad/s).
    fn random(rng: &mut SplitMix64, terms: &[([f64; 2], [f64; 2])]) -> Sines {
        Sines(
            terms
                .iter()
                .map(|&(a, w)| {
                    [
                        rng.range(a[0], a[1]),
                        rng.range(w[0], w[1]),
                        rng.range(0.0, std::f64::consts::TAU),
                    ]
                })
                .collect(),
        )
    }

    #[inline]
    fn eval(&self, t: f64) -> f64 {
        self.0.iter().map(|[a, w, p]| a * (w * t + p).sin()).sum()
    }

    fn max_abs(&self) -> f64 {
        self.0.iter().map(|[a, _, _]| a.abs()).sum()
    }
}

/// Hz to rad/s.
fn hz(f: f64) -> f64 {
    std::f64::consts::TAU * f
}

/// How the rig is moved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Movement {
    /// Carried by hand: smooth motion, no vibration.
    HandHeld,
    /// Flown: the body tilts with its thrust, wobbles and vibrates with the motors.
    Flight,
}

/// The body trajectory of one run.
#[derive(Clone, Debug)]
pub(crate) struct Trajectory {
    movement: Movement,
    /// Where the cameras' optical axis meets the floor, around `centre0`.
    centre0: [f64; 2],
    centre: [Sines; 2],
    height0: f64,
    height: Sines,
    yaw0: f64,
    yaw: Sines,
    /// Roll and pitch, radians.
    tilt: [Sines; 2],
    /// Flight only: low-frequency attitude wobble and motor vibration, radians about body axes.
    wobble: [Sines; 3],
    vibration: [Sines; 3],
    /// Flight only: translational vibration, metres.
    shake: [Sines; 3],
    /// Horizontal distance from the body to where the optical axis meets the floor, per metre of
    /// height, and its offset: `look = (height - cam_down) / tan(tilt) + cam_forward`.
    cam_forward: f64,
    cam_down: f64,
    tan_tilt: f64,
}

impl Trajectory {
    /// A random trajectory for `movement` whose optical-axis footprint wanders over the square
    /// `[-area, area]²` around the origin; the body stays 0.5–2 m above the floor.
    /// The camera rig sits `cam_forward` metres ahead of and `cam_down` below the body origin and
    /// looks down at `tilt` radians below the horizon.
    pub fn random(
        movement: Movement,
        area: f64,
        cam_forward: f64,
        cam_down: f64,
        tilt: f64,
        rng: &mut SplitMix64,
    ) -> Trajectory {
        let a = area;
        let centre = [
            Sines::random(
                rng,
                &[
                    ([0.45 * a, 0.6 * a], [0.25, 0.5]),
                    ([0.06, 0.12], [0.6, 1.2]),
                ],
            ),
            Sines::random(
                rng,
                &[
                    ([0.45 * a, 0.6 * a], [0.2, 0.45]),
                    ([0.06, 0.12], [0.7, 1.3]),
                ],
            ),
        ];
        let height0 = rng.range(1.0, 1.3);
        let height = Sines::random(
            rng,
            &[([0.15, 0.25], [0.3, 0.6]), ([0.03, 0.08], [0.8, 1.5])],
        );
        let yaw0 = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        let yaw = Sines::random(
            rng,
            &[([0.2, 0.4], [0.15, 0.35]), ([0.05, 0.1], [0.5, 1.0])],
        );
        let (tilt_s, wobble, vibration, shake) = match movement {
            Movement::HandHeld => {
                let t = || [([0.02, 0.05], [0.4, 1.2]), ([0.005, 0.015], [1.5, 4.0])];
                (
                    [Sines::random(rng, &t()), Sines::random(rng, &t())],
                    Default::default(),
                    Default::default(),
                    Default::default(),
                )
            }
            Movement::Flight => {
                let t = || [([0.005, 0.015], [0.5, 1.5])];
                let w = || {
                    [
                        ([0.004, 0.009], [hz(2.0), hz(6.0)]),
                        ([0.002, 0.005], [hz(3.0), hz(8.0)]),
                    ]
                };
                let v = || {
                    [
                        ([0.0008, 0.0018], [hz(38.0), hz(62.0)]),
                        ([0.0003, 0.0008], [hz(70.0), hz(110.0)]),
                    ]
                };
                let s = || [([0.00001, 0.00003], [hz(38.0), hz(62.0)])];
                (
                    [Sines::random(rng, &t()), Sines::random(rng, &t())],
                    [
                        Sines::random(rng, &w()),
                        Sines::random(rng, &w()),
                        Sines::random(rng, &w()),
                    ],
                    [
                        Sines::random(rng, &v()),
                        Sines::random(rng, &v()),
                        Sines::random(rng, &v()),
                    ],
                    [
                        Sines::random(rng, &s()),
                        Sines::random(rng, &s()),
                        Sines::random(rng, &s()),
                    ],
                )
            }
        };
        Trajectory {
            movement,
            centre0: [0.0, 0.0],
            centre,
            height0,
            height,
            yaw0,
            yaw,
            tilt: tilt_s,
            wobble,
            vibration,
            shake,
            cam_forward,
            cam_down,
            tan_tilt: tilt.tan(),
        }
    }

    /// The lowest and highest body height the trajectory can reach, metres.
    pub fn height_range(&self) -> (f64, f64) {
        let m = self.height.max_abs();
        (self.height0 - m, self.height0 + m)
    }

    #[inline]
    fn yaw_at(&self, t: f64) -> f64 {
        self.yaw0 + self.yaw.eval(t)
    }

    /// Body position without vibration, world frame, metres.
    fn smooth_position(&self, t: f64) -> Vector3<f64> {
        let h = self.height0 + self.height.eval(t);
        let yaw = self.yaw_at(t);
        let look = (h - self.cam_down) / self.tan_tilt + self.cam_forward;
        let cx = self.centre0[0] + self.centre[0].eval(t);
        let cy = self.centre0[1] + self.centre[1].eval(t);
        Vector3::new(cx - look * yaw.cos(), cy - look * yaw.sin(), h)
    }

    /// Body position, world frame, metres.
    pub fn position(&self, t: f64) -> Vector3<f64> {
        let p = self.smooth_position(t);
        match self.movement {
            Movement::HandHeld => p,
            Movement::Flight => {
                p + Vector3::new(
                    self.shake[0].eval(t),
                    self.shake[1].eval(t),
                    self.shake[2].eval(t),
                )
            }
        }
    }

    /// Body velocity, world frame, m/s (central difference, step 10 µs).
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        let h = 1e-5;
        (self.position(t + h) - self.position(t - h)) / (2.0 * h)
    }

    /// Body orientation: maps body coordinates to world coordinates.
    pub fn rotation(&self, t: f64) -> Matrix3<f64> {
        let yaw = self.yaw_at(t);
        let roll = self.tilt[0].eval(t);
        let pitch = self.tilt[1].eval(t);
        match self.movement {
            Movement::HandHeld => *Rotation3::from_euler_angles(roll, pitch, yaw).matrix(),
            Movement::Flight => {
                // Thrust along body z balances gravity and the smooth acceleration.
                let h = 1e-3;
                let acc = (self.smooth_position(t + h) - 2.0 * self.smooth_position(t)
                    + self.smooth_position(t - h))
                    / (h * h);
                let b3 = (acc - Vector3::from(GRAVITY)).normalize();
                let heading = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
                let b2 = b3.cross(&heading).normalize();
                let b1 = b2.cross(&b3);
                let thrust = Matrix3::from_columns(&[b1, b2, b3]);
                let gust = Rotation3::from_euler_angles(roll, pitch, 0.0);
                let v = Vector3::new(
                    self.wobble[0].eval(t) + self.vibration[0].eval(t),
                    self.wobble[1].eval(t) + self.vibration[1].eval(t),
                    self.wobble[2].eval(t) + self.vibration[2].eval(t),
                );
                thrust * gust.matrix() * Rotation3::new(v).matrix()
            }
        }
    }

    /// The body angular velocity averaged over `[t - dt/2, t + dt/2]`, body frame, rad/s.
    pub fn mean_angular_velocity(&self, t: f64, dt: f64) -> Vector3<f64> {
        let r0 = self.rotation(t - dt / 2.0);
        let r1 = self.rotation(t + dt / 2.0);
        let rel = Rotation3::from_matrix(&(r0.transpose() * r1));
        rel.scaled_axis() / dt
    }

    /// The specific force averaged over `[t - dt/2, t + dt/2]` in the body frame at `t`, m/s²:
    /// `R(t)^T (mean acceleration - g)`.
    pub fn mean_specific_force(&self, t: f64, dt: f64) -> Vector3<f64> {
        let a = (self.velocity(t + dt / 2.0) - self.velocity(t - dt / 2.0)) / dt;
        self.rotation(t).transpose() * (a - Vector3::from(GRAVITY))
    }
}

/// A quaternion `[w, x, y, z]` (w first, w >= 0) of a rotation matrix.
pub(crate) fn quat_wxyz(r: &Matrix3<f64>) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_matrix(r);
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    if w < 0.0 {
        [-w, -x, -y, -z]
    } else {
        [w, x, y, z]
    }
}
