//! The immutable kinematic tree: bodies, joints, frames and collision shapes.
//!
//! A [`Model`] is built once from a URDF ([`Model::from_urdf_str`]) and never modified by the
//! algorithms. Fixed joints are merged into their parent body (combined inertia), the links they
//! attach are kept as frames. The root link is attached to the world by a free flyer.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::{ModelError, Result};
use crate::spatial::{axis_angle, Inertia, Motion, SE3};

/// Standard gravity, m/s^2, along world -z.
pub const STANDARD_GRAVITY: f64 = 9.81;

/// The kind of a one-degree-of-freedom joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about the axis with position limits.
    Revolute,
    /// Rotation about the axis without position limits (wheels).
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// The URDF spelling of the kind.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// Limits of one joint, in SI units (rad or m; N m or N).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct JointLimits {
    /// Lower position limit (`-inf` for continuous joints).
    pub lower: f64,
    /// Upper position limit (`+inf` for continuous joints).
    pub upper: f64,
    /// Maximum absolute effort: N m (revolute) or N (prismatic).
    pub effort: f64,
    /// Maximum absolute velocity: rad/s or m/s.
    pub velocity: f64,
}

/// One actuated joint of the tree (the free flyer is not a `Joint`).
#[derive(Clone, Debug)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Revolute, continuous or prismatic.
    pub kind: JointKind,
    /// Unit axis in the joint (child body) frame.
    pub axis: Vector3<f64>,
    /// The body this joint moves.
    pub body: usize,
    /// Index of this joint's coordinate in q.
    pub idx_q: usize,
    /// Index of this joint's rate in v.
    pub idx_v: usize,
    /// Position, effort and velocity limits.
    pub limits: JointLimits,
    /// Viscous damping from the URDF `<dynamics>`, N m s/rad (0 when absent).
    pub damping: f64,
    /// Coulomb friction from the URDF `<dynamics>`, N m (0 when absent).
    pub friction: f64,
}

impl Joint {
    /// Motion subspace `S` of the joint in its own frame (unit joint rate).
    #[inline]
    pub fn motion_subspace(&self) -> Motion {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => Motion::new(Vector3::zeros(), self.axis),
            JointKind::Prismatic => Motion::new(self.axis, Vector3::zeros()),
        }
    }

    /// Placement of the joint's child frame relative to its zero position for coordinate `q`.
    #[inline]
    pub fn joint_transform(&self, q: f64) -> SE3 {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => {
                SE3::new(axis_angle(&self.axis, q), Vector3::zeros())
            }
            JointKind::Prismatic => SE3::new(Matrix3::identity(), self.axis * q),
        }
    }
}

/// A rigid body: a moving link with every link fixed to it merged in.
#[derive(Clone, Debug)]
pub struct Body {
    /// Name of the link that carries the body frame.
    pub name: String,
    /// Parent body; `None` for the root, which the free flyer attaches to the world.
    pub parent: Option<usize>,
    /// The joint moving this body (`None` for the root).
    pub joint: Option<usize>,
    /// Placement of the joint frame in the parent body frame at zero joint position.
    pub placement: SE3,
    /// Combined inertia of the body and all links fixed to it, in the body frame.
    pub inertia: Inertia,
    /// This body and its ancestors, from the root down.
    pub support: Vec<usize>,
}

/// Whether a frame is a moving link (a body frame) or a link attached by a fixed joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameKind {
    /// The frame of a body (the child link of a moving joint, or the root).
    Body,
    /// A link attached by a chain of fixed joints.
    Fixed,
}

/// A named frame: every URDF link becomes one.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The link name.
    pub name: String,
    /// The body the frame is rigidly attached to.
    pub body: usize,
    /// Placement of the frame in the body frame.
    pub placement: SE3,
    /// Body or fixed.
    pub kind: FrameKind,
}

/// A primitive collision shape (meshes are kept as names only: dynamics never needs them).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Geometry {
    /// Box with full side lengths, m.
    Box {
        /// Side lengths along x, y, z.
        size: [f64; 3],
    },
    /// Cylinder along its local z axis.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Length, m.
        length: f64,
    },
    /// Capsule along its local z axis.
    Capsule {
        /// Radius, m.
        radius: f64,
        /// Length of the cylindrical part, m.
        length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// A mesh file, not loaded.
    Mesh {
        /// The file name as written in the URDF.
        filename: String,
    },
}

/// A collision shape attached to a body.
#[derive(Clone, Debug)]
pub struct Collision {
    /// The body carrying the shape.
    pub body: usize,
    /// The URDF link the shape was declared on.
    pub link: String,
    /// Placement of the shape in the body frame.
    pub placement: SE3,
    /// The shape.
    pub geometry: Geometry,
}

/// The kinematic and inertial model of a floating-base robot (immutable).
///
/// Conventions (Pinocchio's free flyer):
/// `q = [x y z qx qy qz qw, joint positions...]` (`nq = 7 + n`) and
/// `v = [linear velocity in base frame, angular velocity in base frame, joint rates...]`
/// (`nv = 6 + n`). Joints are numbered depth-first, children in URDF file order.
#[derive(Clone, Debug)]
pub struct Model {
    /// Robot name from the URDF.
    pub name: String,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    frames: Vec<Frame>,
    collisions: Vec<Collision>,
    joint_index: HashMap<String, usize>,
    frame_index: HashMap<String, usize>,
    /// Gravity acceleration in the world frame, m/s^2 (default `[0, 0, -9.81]`).
    pub gravity: Vector3<f64>,
}

impl Model {
    /// Reads a URDF file. Meshes are not opened.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ModelError::Io { path: path.to_path_buf(), source })?;
        Self::from_urdf_str(&text)
    }

    /// Builds the model from URDF text, with a free flyer at the root link.
    pub fn from_urdf_str(text: &str) -> Result<Self> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::UrdfParse(e.to_string()))?;
        Builder::new(&robot)?.build(robot.name.clone())
    }

    /// Configuration dimension `7 + n`.
    pub fn nq(&self) -> usize {
        7 + self.joints.len()
    }

    /// Velocity dimension `6 + n`.
    pub fn nv(&self) -> usize {
        6 + self.joints.len()
    }

    /// The bodies, root first, parents before children.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// The actuated joints in model order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// All frames (one per URDF link).
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// All primitive and mesh collision shapes.
    pub fn collisions(&self) -> &[Collision] {
        &self.collisions
    }

    /// Joint names in model order.
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// Frame names in model order.
    pub fn frame_names(&self) -> Vec<String> {
        self.frames.iter().map(|f| f.name.clone()).collect()
    }

    /// Index of a joint by name; the error lists the valid names.
    pub fn joint_id(&self, name: &str) -> Result<usize> {
        self.joint_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::UnknownJoint { name: name.to_string(), valid: self.joint_names() })
    }

    /// The joint of a name.
    pub fn joint(&self, name: &str) -> Result<&Joint> {
        Ok(&self.joints[self.joint_id(name)?])
    }

    /// Index of a frame by name; the error lists the valid names.
    pub fn frame_id(&self, name: &str) -> Result<usize> {
        self.frame_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::UnknownFrame { name: name.to_string(), valid: self.frame_names() })
    }

    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.inertia.mass).sum()
    }

    /// The neutral configuration: base at the origin with identity orientation, joints at zero.
    pub fn neutral(&self) -> nalgebra::DVector<f64> {
        let mut q = nalgebra::DVector::zeros(self.nq());
        q[6] = 1.0;
        q
    }

    /// Names of the entries of q, for error messages and CSV headers.
    pub fn q_layout(&self) -> String {
        let mut s = String::from("x, y, z, qx, qy, qz, qw");
        for j in &self.joints {
            s.push_str(", ");
            s.push_str(&j.name);
        }
        s
    }

    /// Names of the entries of v, for error messages and CSV headers.
    pub fn v_layout(&self) -> String {
        let mut s = String::from("vx, vy, vz, wx, wy, wz (base frame)");
        for j in &self.joints {
            s.push_str(", ");
            s.push_str(&j.name);
        }
        s
    }

    /// Checks that `q` has length nq, is finite and has a unit base quaternion.
    pub fn check_configuration(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.nq() {
            return Err(ModelError::Dimension {
                what: "q",
                expected: self.nq(),
                got: q.len(),
                layout: self.q_layout(),
            });
        }
        if let Some(i) = q.iter().position(|x| !x.is_finite()) {
            return Err(ModelError::InvalidConfiguration(format!("q[{i}] is not finite")));
        }
        let norm = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(ModelError::InvalidConfiguration(format!(
                "the base quaternion q[3..7] = [qx, qy, qz, qw] must have unit norm, got norm {norm}"
            )));
        }
        Ok(())
    }

    /// Checks that `v` has length nv and is finite.
    pub fn check_velocity(&self, v: &[f64], what: &'static str) -> Result<()> {
        if v.len() != self.nv() {
            return Err(ModelError::Dimension { what, expected: self.nv(), got: v.len(), layout: self.v_layout() });
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(ModelError::InvalidConfiguration(format!("{what}[{i}] is not finite")));
        }
        Ok(())
    }
}

/// Checks an inertia tensor about the centre of mass for physical validity.
fn check_inertia(link: &str, mass: f64, inertia: &Matrix3<f64>) -> Result<()> {
    let bad = |reason: String| Err(ModelError::NonPhysicalInertia { link: link.to_string(), reason });
    if !mass.is_finite() || mass < 0.0 {
        return bad(format!("mass {mass} kg must be finite and non-negative"));
    }
    if inertia.iter().any(|x| !x.is_finite()) {
        return bad("inertia has non-finite entries".to_string());
    }
    let scale = inertia.trace().abs().max(1e-12);
    let eig = SymmetricEigen::new(*inertia).eigenvalues;
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    let tol = 1e-9 * scale;
    if a < -tol || b < -tol || c < -tol {
        return bad(format!("principal moments {a:.6e}, {b:.6e}, {c:.6e} must be non-negative"));
    }
    if a + b < c - tol || b + c < a - tol || a + c < b - tol {
        return bad(format!(
            "principal moments {a:.6e}, {b:.6e}, {c:.6e} violate the triangle inequality (each at most the sum of the other two)"
        ));
    }
    Ok(())
}

/// How a link popped from the visit stack attaches to the tree.
#[derive(Clone, Copy)]
enum Attach {
    Root,
    Fixed { body: usize },
    Moving { joint: usize, parent_body: usize },
}

struct Visit {
    link: usize,
    attach: Attach,
    /// Placement of the link (Fixed) or of the joint frame (Moving) in the attaching body.
    placement: SE3,
}

struct Builder<'a> {
    robot: &'a urdf_rs::Robot,
    link_index: HashMap<&'a str, usize>,
    /// Joints leaving each link, in file order.
    children: Vec<Vec<usize>>,
    root: usize,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    frames: Vec<Frame>,
    collisions: Vec<Collision>,
}

impl<'a> Builder<'a> {
    fn new(robot: &'a urdf_rs::Robot) -> Result<Self> {
        let mut link_index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), i).is_some() {
                return Err(ModelError::Duplicate { what: "link", name: l.name.clone() });
            }
        }
        let mut joint_names = HashMap::new();
        let mut parents: Vec<Vec<String>> = vec![Vec::new(); robot.links.len()];
        let mut children = vec![Vec::new(); robot.links.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            if joint_names.insert(j.name.as_str(), ji).is_some() {
                return Err(ModelError::Duplicate { what: "joint", name: j.name.clone() });
            }
            let parent = *link_index.get(j.parent.link.as_str()).ok_or_else(|| ModelError::UnknownLink {
                joint: j.name.clone(),
                role: "parent",
                link: j.parent.link.clone(),
            })?;
            let child = *link_index.get(j.child.link.as_str()).ok_or_else(|| ModelError::UnknownLink {
                joint: j.name.clone(),
                role: "child",
                link: j.child.link.clone(),
            })?;
            parents[child].push(j.name.clone());
            children[parent].push(ji);
        }
        if let Some((i, js)) = parents.iter().enumerate().find(|(_, p)| p.len() > 1) {
            return Err(ModelError::Loop { link: robot.links[i].name.clone(), joints: js.clone() });
        }
        let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parents[i].is_empty()).collect();
        if roots.len() != 1 {
            return Err(ModelError::Roots { roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect() });
        }
        Ok(Self {
            robot,
            link_index,
            children,
            root: roots[0],
            bodies: Vec::new(),
            joints: Vec::new(),
            frames: Vec::new(),
            collisions: Vec::new(),
        })
    }

    fn build(mut self, name: String) -> Result<Model> {
        let root_name = self.robot.links[self.root].name.clone();
        self.bodies.push(Body {
            name: root_name,
            parent: None,
            joint: None,
            placement: SE3::identity(),
            inertia: Inertia::zero(),
            support: vec![0],
        });
        // Depth-first visit with an explicit stack, so bodies are numbered parents first and
        // siblings in file order.
        let mut stack = vec![Visit { link: self.root, attach: Attach::Root, placement: SE3::identity() }];
        while let Some(visit) = stack.pop() {
            let (body, placement) = match visit.attach {
                Attach::Root => (0, SE3::identity()),
                Attach::Fixed { body } => (body, visit.placement),
                Attach::Moving { joint, parent_body } => (self.add_body(visit.link, joint, parent_body, &visit.placement)?, SE3::identity()),
            };
            let kind = if matches!(visit.attach, Attach::Fixed { .. }) { FrameKind::Fixed } else { FrameKind::Body };
            self.add_link(visit.link, body, &placement, kind)?;
            for &ji in self.children[visit.link].iter().rev() {
                let j = &self.robot.joints[ji];
                let child = self.link_index[j.child.link.as_str()];
                let origin = SE3::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
                let placement = placement.compose(&origin);
                let attach = match j.joint_type {
                    urdf_rs::JointType::Fixed => Attach::Fixed { body },
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic => {
                        Attach::Moving { joint: ji, parent_body: body }
                    }
                    ref other => {
                        return Err(ModelError::UnsupportedJoint {
                            joint: j.name.clone(),
                            kind: format!("{other:?}").to_lowercase(),
                        })
                    }
                };
                stack.push(Visit { link: child, attach, placement });
            }
        }
        self.check_masses()?;
        let joint_index = self.joints.iter().enumerate().map(|(i, j)| (j.name.clone(), i)).collect();
        let frame_index = self.frames.iter().enumerate().map(|(i, f)| (f.name.clone(), i)).collect();
        Ok(Model {
            name,
            bodies: self.bodies,
            joints: self.joints,
            frames: self.frames,
            collisions: self.collisions,
            joint_index,
            frame_index,
            gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        })
    }

    /// Creates the body moved by URDF joint `ji` (child link `link`), placed at `placement` in its
    /// parent body.
    fn add_body(&mut self, link: usize, ji: usize, parent_body: usize, placement: &SE3) -> Result<usize> {
        let j = &self.robot.joints[ji];
        let new_body = self.bodies.len();
        let joint_id = self.joints.len();
        let axis = Vector3::from(j.axis.xyz.0);
        let norm = axis.norm();
        if !norm.is_finite() || norm < 1e-12 {
            return Err(ModelError::InvalidAxis { joint: j.name.clone(), axis: j.axis.xyz.0 });
        }
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            _ => JointKind::Prismatic,
        };
        let (lower, upper) = match kind {
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            _ => (j.limit.lower, j.limit.upper),
        };
        if lower.is_nan() || upper.is_nan() || lower > upper {
            return Err(ModelError::InvalidLimits {
                joint: j.name.clone(),
                reason: format!("lower {lower} must not exceed upper {upper}"),
            });
        }
        if !(j.limit.effort >= 0.0 && j.limit.velocity >= 0.0) {
            return Err(ModelError::InvalidLimits {
                joint: j.name.clone(),
                reason: format!("effort {} and velocity {} must be non-negative", j.limit.effort, j.limit.velocity),
            });
        }
        let (damping, friction) = j.dynamics.as_ref().map_or((0.0, 0.0), |d| (d.damping, d.friction));
        let mut support = self.bodies[parent_body].support.clone();
        support.push(new_body);
        self.bodies.push(Body {
            name: self.robot.links[link].name.clone(),
            parent: Some(parent_body),
            joint: Some(joint_id),
            placement: *placement,
            inertia: Inertia::zero(),
            support,
        });
        self.joints.push(Joint {
            name: j.name.clone(),
            kind,
            axis: axis / norm,
            body: new_body,
            idx_q: 7 + joint_id,
            idx_v: 6 + joint_id,
            limits: JointLimits { lower, upper, effort: j.limit.effort, velocity: j.limit.velocity },
            damping,
            friction,
        });
        Ok(new_body)
    }

    /// Adds one link as a frame of `body` at `placement`, merging its inertia and collisions.
    fn add_link(&mut self, link: usize, body: usize, placement: &SE3, kind: FrameKind) -> Result<()> {
        let l = &self.robot.links[link];
        self.frames.push(Frame { name: l.name.clone(), body, placement: *placement, kind });

        let inertial = &l.inertial;
        let i = &inertial.inertia;
        let tensor = Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
        check_inertia(&l.name, inertial.mass.value, &tensor)?;
        let in_link = SE3::from_xyz_rpy(inertial.origin.xyz.0, inertial.origin.rpy.0);
        let link_inertia = Inertia { mass: inertial.mass.value, lever: Vector3::zeros(), inertia_com: tensor };
        let in_body = placement.compose(&in_link).act_inertia(&link_inertia);
        self.bodies[body].inertia = self.bodies[body].inertia.add(&in_body);

        for c in &l.collision {
            let geometry = match &c.geometry {
                urdf_rs::Geometry::Box { size } => Geometry::Box { size: size.0 },
                urdf_rs::Geometry::Cylinder { radius, length } => Geometry::Cylinder { radius: *radius, length: *length },
                urdf_rs::Geometry::Capsule { radius, length } => Geometry::Capsule { radius: *radius, length: *length },
                urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere { radius: *radius },
                urdf_rs::Geometry::Mesh { filename, .. } => Geometry::Mesh { filename: filename.clone() },
            };
            self.collisions.push(Collision {
                body,
                link: l.name.clone(),
                placement: placement.compose(&SE3::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0)),
                geometry,
            });
        }
        Ok(())
    }

    /// Every moving joint must move something with mass or inertia, else M is singular.
    fn check_masses(&self) -> Result<()> {
        let mut subtree: Vec<Inertia> = self.bodies.iter().map(|b| b.inertia).collect();
        for i in (1..self.bodies.len()).rev() {
            let b = &self.bodies[i];
            if let Some(p) = b.parent {
                let moved = b.placement.act_inertia(&subtree[i]);
                subtree[p] = subtree[p].add(&moved);
            }
        }
        for (i, b) in self.bodies.iter().enumerate() {
            let y = &subtree[i];
            if y.mass <= 0.0 && y.inertia_com.trace() <= 0.0 {
                let joint = b.joint.map_or("root (free flyer)".to_string(), |j| self.joints[j].name.clone());
                return Err(ModelError::MissingInertia { joint, link: b.name.clone() });
            }
        }
        Ok(())
    }
}
