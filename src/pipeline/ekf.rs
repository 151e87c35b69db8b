//! The position filter of paper Section 2.6: a Kalman filter over the 12 states of eq. (1) —
//! position, velocity and acceleration in the world frame and the accelerometer's bias in the
//! body frame — fed by the IMU and corrected by accepted ICP positions.
//!
//! The paper's printed equations are garbled (eq. 3 gives `v_k = Δt a_{k-1}` and eq. 4 has no
//! readable index sets), so this implements the standard constant-acceleration model they
//! describe: `p += v Δt + a Δt²/2`, `v += a Δt`, `a` and the bias constant, both driven by white
//! noise (jerk for `a`, a random walk for the bias). The orientation is not a state: as in the
//! paper it comes from the IMU's own attitude (or the integrated gyro), and with it each
//! accelerometer sample `f` (body frame) observes `R f + g = a + R b`, a measurement linear in the
//! state. An accepted ICP pose observes the position. World frame: z up, gravity `(0, 0, −9.81)`.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

type State = SVector<f64, 12>;
type Cov = SMatrix<f64, 12, 12>;

/// Standard gravity in the world frame, m/s².
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// The filter.
#[derive(Clone, Debug)]
pub struct Ekf {
    x: State,
    p: Cov,
    jerk_noise: f64,
    bias_noise: f64,
    accel_noise: f64,
}

impl Ekf {
    /// At rest at the origin, with accelerometer bias `bias` (body frame). Noise parameters:
    /// `jerk_noise` (m/s³ per √s), `bias_noise` (m/s² per √s), `accel_noise` (m/s² per sample).
    pub fn new(bias: [f64; 3], jerk_noise: f64, bias_noise: f64, accel_noise: f64) -> Self {
        let mut x = State::zeros();
        x.fixed_rows_mut::<3>(9).copy_from(&Vector3::from(bias));
        let mut p = Cov::zeros();
        for i in 0..3 {
            p[(i, i)] = 1e-6;
            p[(3 + i, 3 + i)] = 0.25;
            p[(6 + i, 6 + i)] = 1.0;
            p[(9 + i, 9 + i)] = 0.05 * 0.05;
        }
        Self {
            x,
            p,
            jerk_noise,
            bias_noise,
            accel_noise,
        }
    }

    /// Position, world frame, metres.
    pub fn position(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(0).into_owned()
    }

    /// Velocity, world frame, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(3).into_owned()
    }

    /// Acceleration, world frame, m/s².
    pub fn acceleration(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(6).into_owned()
    }

    /// Accelerometer bias, body frame, m/s².
    pub fn bias(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(9).into_owned()
    }

    /// Covariance of the position, m².
    pub fn position_covariance(&self) -> Matrix3<f64> {
        self.p.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// Covariance of the velocity, (m/s)².
    pub fn velocity_covariance(&self) -> Matrix3<f64> {
        self.p.fixed_view::<3, 3>(3, 3).into_owned()
    }

    /// Propagates the state by `dt` seconds.
    pub fn predict(&mut self, dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        let mut f = Cov::identity();
        let (dt2, dt3, dt4, dt5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
        for i in 0..3 {
            f[(i, 3 + i)] = dt;
            f[(i, 6 + i)] = 0.5 * dt2;
            f[(3 + i, 6 + i)] = dt;
        }
        self.x = f * self.x;
        let qj = self.jerk_noise * self.jerk_noise;
        let qb = self.bias_noise * self.bias_noise;
        let mut q = Cov::zeros();
        for i in 0..3 {
            let (p, v, a, b) = (i, 3 + i, 6 + i, 9 + i);
            q[(p, p)] = qj * dt5 / 20.0;
            q[(p, v)] = qj * dt4 / 8.0;
            q[(p, a)] = qj * dt3 / 6.0;
            q[(v, p)] = q[(p, v)];
            q[(v, v)] = qj * dt3 / 3.0;
            q[(v, a)] = qj * dt2 / 2.0;
            q[(a, p)] = q[(p, a)];
            q[(a, v)] = q[(v, a)];
            q[(a, a)] = qj * dt;
            q[(b, b)] = qb * dt;
        }
        self.p = f * self.p * f.transpose() + q;
    }

    fn update<const M: usize>(
        &mut self,
        z: SVector<f64, M>,
        h: SMatrix<f64, M, 12>,
        r: SMatrix<f64, M, M>,
    ) -> bool {
        let y = z - h * self.x;
        let s = h * self.p * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return false;
        };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * y;
        // Joseph form: stays symmetric and positive.
        let ikh = Cov::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        true
    }

    /// One accelerometer sample `f` (body frame, m/s²) with the body's orientation `r`
    /// (world ← body): observes `R f + g = a + R b`.
    pub fn update_accel(&mut self, f: [f64; 3], r: &Matrix3<f64>) -> bool {
        let z = r * Vector3::from(f) + Vector3::from(GRAVITY);
        let mut h = SMatrix::<f64, 3, 12>::zeros();
        h.fixed_view_mut::<3, 3>(0, 6)
            .copy_from(&Matrix3::identity());
        h.fixed_view_mut::<3, 3>(0, 9).copy_from(r);
        let noise = self.accel_noise * self.accel_noise;
        self.update(z, h, Matrix3::identity() * noise)
    }

    /// An observed position (world frame, metres) with standard deviation `sigma` per axis.
    pub fn update_position(&mut self, position: &Vector3<f64>, sigma: f64) -> bool {
        let mut h = SMatrix::<f64, 3, 12>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        self.update(*position, h, Matrix3::identity() * (sigma * sigma))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A body moving on a circle at constant height with a fixed orientation: the filter, fed
    /// biased noisy accelerometer samples at 200 Hz and noisy positions at 10 Hz, tracks the
    /// position within 1 cm and learns the bias.
    #[test]
    fn converges_on_imu_and_positions_and_learns_the_bias() {
        let bias = [0.1, -0.05, 0.08];
        let mut ekf = Ekf::new([0.0; 3], 5.0, 0.01, 0.05);
        let r = Matrix3::identity();
        let mut seed = 1u64;
        let mut noise = || {
            // SplitMix64 to a uniform in [-1, 1), scaled: zero mean, small.
            seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = seed;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        };
        let (w, radius) = (0.5f64, 0.5f64);
        let pos =
            |t: f64| Vector3::new(radius * (w * t).cos() - radius, radius * (w * t).sin(), 0.0);
        let acc = |t: f64| {
            Vector3::new(
                -radius * w * w * (w * t).cos(),
                -radius * w * w * (w * t).sin(),
                0.0,
            )
        };
        // Start with the true velocity known roughly.
        ekf.x
            .fixed_rows_mut::<3>(3)
            .copy_from(&Vector3::new(0.0, radius * w, 0.0));
        let dt = 0.005;
        for k in 1..=12_000 {
            let t = k as f64 * dt;
            ekf.predict(dt);
            let a = acc(t);
            let f = a - Vector3::from(GRAVITY) + Vector3::from(bias);
            ekf.update_accel(
                [
                    f.x + 0.05 * noise(),
                    f.y + 0.05 * noise(),
                    f.z + 0.05 * noise(),
                ],
                &r,
            );
            if k % 20 == 0 {
                let p = pos(t) + Vector3::new(noise(), noise(), noise()) * 0.005;
                ekf.update_position(&p, 0.01);
            }
        }
        let t = 12_000.0 * dt;
        assert!(
            (ekf.position() - pos(t)).norm() < 0.01,
            "{}",
            ekf.position() - pos(t)
        );
        assert!(
            (ekf.bias() - Vector3::from(bias)).norm() < 0.02,
            "{}",
            ekf.bias()
        );
        assert!(ekf.position_covariance().trace() < 1e-3);
    }

    /// Without positions the filter integrates the IMU: a constant acceleration for 1 s gives
    /// `a t² / 2` exactly (no noise, no bias).
    #[test]
    fn integrates_the_accelerometer_alone() {
        let mut ekf = Ekf::new([0.0; 3], 0.1, 1e-6, 1e-3);
        ekf.p = Cov::identity() * 1e-9;
        for i in 9..12 {
            ekf.p[(i, i)] = 1e-12;
        }
        let r = Matrix3::identity();
        let a = Vector3::new(0.2, 0.0, 0.0);
        for _ in 0..200 {
            ekf.predict(0.005);
            let f = a - Vector3::from(GRAVITY);
            ekf.update_accel([f.x, f.y, f.z], &r);
        }
        assert!((ekf.position().x - 0.1).abs() < 2e-3, "{}", ekf.position());
        assert!((ekf.velocity().x - 0.2).abs() < 5e-3, "{}", ekf.velocity());
    }
}
