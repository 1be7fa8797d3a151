//! Spatial algebra in Pinocchio's conventions.
//!
//! A spatial motion is `[linear; angular]` (the linear part is the velocity of the point at the
//! frame's origin), a spatial force is `[force; torque about the origin]`. `SE3` is a placement
//! `aMb` mapping coordinates of frame b into frame a: `p_a = R p_b + t`.

use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector3, Vector6};

/// Skew-symmetric matrix `[v]x` such that `[v]x w = v x w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation of the URDF `rpy` convention: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rpy_to_matrix(rpy: [f64; 3]) -> Matrix3<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation by `angle` about the unit vector `axis` (Rodrigues' formula).
#[inline]
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}

/// Rigid placement `aMb`: rotation and translation of frame b expressed in frame a.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SE3 {
    /// Rotation matrix `aRb`.
    pub rotation: Matrix3<f64>,
    /// Position of b's origin in a, metres.
    pub translation: Vector3<f64>,
}

impl Default for SE3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl SE3 {
    /// The identity placement.
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// Placement from a rotation matrix and a translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self { rotation, translation }
    }

    /// Placement from a URDF `<origin xyz rpy>`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self { rotation: rpy_to_matrix(rpy), translation: Vector3::from(xyz) }
    }

    /// Composition `aMc = aMb * bMc`.
    #[inline]
    pub fn compose(&self, other: &SE3) -> SE3 {
        SE3 {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Inverse placement `bMa`.
    #[inline]
    pub fn inverse(&self) -> SE3 {
        let rt = self.rotation.transpose();
        SE3 { rotation: rt, translation: -(rt * self.translation) }
    }

    /// Maps a point of frame b into frame a.
    #[inline]
    pub fn act_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// Motion expressed in b, re-expressed in a.
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let angular = self.rotation * m.angular;
        Motion { linear: self.rotation * m.linear + self.translation.cross(&angular), angular }
    }

    /// Motion expressed in a, re-expressed in b.
    #[inline]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        let rt = self.rotation.transpose();
        Motion {
            linear: rt * (m.linear - self.translation.cross(&m.angular)),
            angular: rt * m.angular,
        }
    }

    /// Force expressed in b, re-expressed in a.
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let linear = self.rotation * f.linear;
        Force { linear, angular: self.rotation * f.angular + self.translation.cross(&linear) }
    }

    /// Force expressed in a, re-expressed in b.
    #[inline]
    pub fn act_inv_force(&self, f: &Force) -> Force {
        let rt = self.rotation.transpose();
        Force {
            linear: rt * f.linear,
            angular: rt * (f.angular - self.translation.cross(&f.linear)),
        }
    }

    /// Rigid-body inertia expressed in b, re-expressed in a.
    #[inline]
    pub fn act_inertia(&self, y: &Inertia) -> Inertia {
        Inertia {
            mass: y.mass,
            lever: self.act_point(&y.lever),
            inertia_com: self.rotation * y.inertia_com * self.rotation.transpose(),
        }
    }

    /// The rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        quaternion_from_matrix(&self.rotation)
    }

    /// Quaternion components in the `[qx, qy, qz, qw]` order of Pinocchio and Isaac Gym.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let q = self.quaternion();
        [q.i, q.j, q.k, q.w]
    }
}

/// Spatial motion (twist or spatial acceleration), `[linear; angular]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Linear part: velocity of the point at the frame origin, m/s (or m/s^2).
    pub linear: Vector3<f64>,
    /// Angular part, rad/s (or rad/s^2).
    pub angular: Vector3<f64>,
}

impl Motion {
    /// The zero motion.
    pub fn zero() -> Self {
        Self { linear: Vector3::zeros(), angular: Vector3::zeros() }
    }

    /// Motion from its two parts.
    pub fn new(linear: Vector3<f64>, angular: Vector3<f64>) -> Self {
        Self { linear, angular }
    }

    /// `[linear; angular]` as one 6-vector.
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        )
    }

    /// Motion from a `[linear; angular]` 6-vector.
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self { linear: Vector3::new(v[0], v[1], v[2]), angular: Vector3::new(v[3], v[4], v[5]) }
    }

    /// Spatial cross product of motions `self x m`.
    #[inline]
    pub fn cross_motion(&self, m: &Motion) -> Motion {
        Motion {
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
            angular: self.angular.cross(&m.angular),
        }
    }

    /// Dual cross product `self x* f`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            linear: self.angular.cross(&f.linear),
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
        }
    }

    /// Sum of two motions.
    #[inline]
    pub fn add(&self, m: &Motion) -> Motion {
        Motion { linear: self.linear + m.linear, angular: self.angular + m.angular }
    }

    /// Motion scaled by `s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Motion {
        Motion { linear: self.linear * s, angular: self.angular * s }
    }

    /// Power pairing `m . f`.
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.linear.dot(&f.linear) + self.angular.dot(&f.angular)
    }
}

/// Spatial force (wrench), `[force; torque about the frame origin]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    /// Force, N.
    pub linear: Vector3<f64>,
    /// Torque about the frame origin, N m.
    pub angular: Vector3<f64>,
}

impl Force {
    /// The zero force.
    pub fn zero() -> Self {
        Self { linear: Vector3::zeros(), angular: Vector3::zeros() }
    }

    /// Sum of two forces.
    #[inline]
    pub fn add(&self, f: &Force) -> Force {
        Force { linear: self.linear + f.linear, angular: self.angular + f.angular }
    }

    /// `[force; torque]` as one 6-vector.
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.linear.x,
            self.linear.y,
            self.linear.z,
            self.angular.x,
            self.angular.y,
            self.angular.z,
        )
    }
}

/// Rigid-body spatial inertia: mass, centre of mass (lever) and rotational inertia about the
/// centre of mass, all expressed in the body frame (Pinocchio's `Inertia`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub lever: Vector3<f64>,
    /// Rotational inertia about the centre of mass, kg m^2.
    pub inertia_com: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::zero()
    }
}

impl Inertia {
    /// The inertia of nothing.
    pub fn zero() -> Self {
        Self { mass: 0.0, lever: Vector3::zeros(), inertia_com: Matrix3::zeros() }
    }

    /// Momentum `I v` of a body moving with twist `v`.
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        let linear = (v.linear - self.lever.cross(&v.angular)) * self.mass;
        Force { linear, angular: self.inertia_com * v.angular + self.lever.cross(&linear) }
    }

    /// Sum of two rigid inertias expressed in the same frame (parallel-axis theorem).
    pub fn add(&self, other: &Inertia) -> Inertia {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Inertia { mass: 0.0, lever: Vector3::zeros(), inertia_com: self.inertia_com + other.inertia_com };
        }
        let lever = (self.lever * self.mass + other.lever * other.mass) / mass;
        let shift = |y: &Inertia| {
            let d = y.lever - lever;
            y.inertia_com + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * y.mass
        };
        Inertia { mass, lever, inertia_com: shift(self) + shift(other) }
    }

    /// In-place sum, used by the composite-inertia pass of CRBA.
    #[inline]
    pub fn add_assign(&mut self, other: &Inertia) {
        *self = self.add(other);
    }

    /// The 6x6 matrix of this inertia in `[linear; angular]` order.
    pub fn matrix(&self) -> Matrix6<f64> {
        let m = self.mass;
        let c = skew(&self.lever);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c * m));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(c * m));
        let rot = self.inertia_com - c * c * m;
        // Exactly symmetric, whatever the rounding of the products above.
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&((rot + rot.transpose()) * 0.5));
        out
    }

    /// Kinetic energy `1/2 v' I v` of the body moving with twist `v`.
    pub fn kinetic_energy(&self, v: &Motion) -> f64 {
        0.5 * v.dot(&self.mul_motion(v))
    }
}

/// Exponential map of so(3): rotation by the rotation vector `w`.
pub fn exp3(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    if theta < 1e-12 {
        return Matrix3::identity() + skew(w);
    }
    axis_angle(&(w / theta), theta)
}

/// Unit quaternion of a rotation matrix (Shepperd's method, exact for orthonormal input).
#[inline]
pub fn quaternion_from_matrix(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r))
}

/// Logarithm of SO(3): the rotation vector of `r`, angle in [0, pi].
pub fn log3(r: &Matrix3<f64>) -> Vector3<f64> {
    quaternion_from_matrix(r).scaled_axis()
}

/// Left Jacobian factors of SE(3)'s exponential: `V = I + b [w]x + c [w]x^2`.
fn exp6_coefficients(theta: f64) -> (f64, f64) {
    if theta < 1e-4 {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t2 = theta * theta;
        ((1.0 - theta.cos()) / t2, (theta - theta.sin()) / (t2 * theta))
    }
}

/// Exponential map of se(3): the placement reached by moving with constant twist `m` (expressed in
/// the moving frame) for unit time. Used by [`crate::integrate`] for the free flyer, as Pinocchio does.
pub fn exp6(m: &Motion) -> SE3 {
    let w = m.angular;
    let theta = w.norm();
    let (b, c) = exp6_coefficients(theta);
    let wx = skew(&w);
    let v = Matrix3::identity() + wx * b + wx * wx * c;
    SE3 { rotation: exp3(&w), translation: v * m.linear }
}

/// Logarithm of SE(3): the twist `m` with `exp6(m) = placement`.
pub fn log6(placement: &SE3) -> Motion {
    let w = log3(&placement.rotation);
    let theta = w.norm();
    let wx = skew(&w);
    // V^-1 = I - 1/2 [w]x + (1/theta^2) (1 - theta sin / (2 (1 - cos))) [w]x^2
    let k = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / (theta * theta)
    };
    let v_inv = Matrix3::identity() - wx * 0.5 + wx * wx * k;
    Motion { linear: v_inv * placement.translation, angular: w }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_placement() -> SE3 {
        SE3::from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -1.1, 2.0])
    }

    #[test]
    fn rpy_matches_nalgebra_euler_angles() {
        let r = rpy_to_matrix([0.4, -1.1, 2.0]);
        let reference = UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0).to_rotation_matrix();
        assert!((r - reference.matrix()).norm() < 1e-14);
    }

    #[test]
    fn motion_and_force_actions_preserve_power() {
        let m = sample_placement();
        let v = Motion::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, -2.0, 0.5));
        let f = Force { linear: Vector3::new(3.0, -1.0, 2.0), angular: Vector3::new(0.5, 0.4, -0.7) };
        let p_b = v.dot(&f);
        let p_a = m.act_motion(&v).dot(&m.act_force(&f));
        assert!((p_a - p_b).abs() < 1e-12);
        let back = m.act_inv_motion(&m.act_motion(&v));
        assert!((back.to_vector() - v.to_vector()).norm() < 1e-14);
        let back = m.act_inv_force(&m.act_force(&f));
        assert!((back.to_vector() - f.to_vector()).norm() < 1e-14);
    }

    #[test]
    fn transformed_inertia_gives_transformed_momentum() {
        let m = sample_placement();
        let y = Inertia {
            mass: 2.0,
            lever: Vector3::new(0.1, 0.0, -0.2),
            inertia_com: Matrix3::new(0.3, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.25),
        };
        let v = Motion::new(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, -2.0, 0.5));
        let expected = m.act_force(&y.mul_motion(&v));
        let got = m.act_inertia(&y).mul_motion(&m.act_motion(&v));
        assert!((expected.to_vector() - got.to_vector()).norm() < 1e-12);
        assert!((y.matrix() * v.to_vector() - y.mul_motion(&v).to_vector()).norm() < 1e-12);
    }

    #[test]
    fn exp6_and_log6_are_inverse() {
        for m in [
            Motion::new(Vector3::new(0.3, -0.1, 0.7), Vector3::new(0.5, 1.2, -0.4)),
            Motion::new(Vector3::new(0.3, -0.1, 0.7), Vector3::new(1e-7, 0.0, 2e-7)),
            Motion::new(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 3.0, 0.0)),
        ] {
            let back = log6(&exp6(&m));
            assert!((back.to_vector() - m.to_vector()).norm() < 1e-9, "{back:?} vs {m:?}");
        }
    }

    #[test]
    fn exp6_is_the_flow_of_a_constant_body_twist() {
        // d/dt exp6(t m) at t = 0 is m itself (expressed in the moving frame).
        let m = Motion::new(Vector3::new(0.3, -0.1, 0.7), Vector3::new(0.5, 1.2, -0.4));
        let h = 1e-6;
        let a = exp6(&m.scale(h));
        let b = exp6(&m.scale(-h));
        let lin = (a.translation - b.translation) / (2.0 * h);
        assert!((lin - m.linear).norm() < 1e-8);
    }
}
