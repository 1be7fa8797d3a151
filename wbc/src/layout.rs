//! The decision vector of the whole-body QPs, by name.

use std::ops::Range;

/// `x = [vdot (nv), f_0 (3), ..., f_{nc-1} (3), w (n_slack)]`: generalized accelerations, the
/// world-frame contact force of each wheel (all wheels that can touch the ground, in wheel
/// order), then the joint-limit slacks (only in the problems that carry them).
///
/// Torques are not variables: they follow from the equations of motion,
/// `tau = (M vdot + h - J_c' f)_joints`, which keeps the problem small (40 instead of 62
/// variables for the wqm) at the cost of dense torque-limit rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    nv: usize,
    n_contacts: usize,
    n_slack: usize,
}

impl Layout {
    /// A layout for `nv` velocities, `n_contacts` wheels and `n_slack` slacks.
    pub fn new(nv: usize, n_contacts: usize, n_slack: usize) -> Self {
        Self { nv, n_contacts, n_slack }
    }

    /// The same layout without slacks.
    pub fn without_slacks(&self) -> Self {
        Self { n_slack: 0, ..*self }
    }

    /// Number of decision variables.
    pub fn n(&self) -> usize {
        self.nv + 3 * self.n_contacts + self.n_slack
    }

    /// Number of velocities.
    pub fn nv(&self) -> usize {
        self.nv
    }

    /// Number of wheel contacts.
    pub fn n_contacts(&self) -> usize {
        self.n_contacts
    }

    /// Number of slacks.
    pub fn n_slack(&self) -> usize {
        self.n_slack
    }

    /// Generalized accelerations.
    pub fn vdot(&self) -> Range<usize> {
        0..self.nv
    }

    /// Index of `vdot[k]`.
    pub fn vdot_at(&self, k: usize) -> usize {
        k
    }

    /// World-frame force of contact `i` (x, y, z).
    pub fn force(&self, i: usize) -> Range<usize> {
        let s = self.nv + 3 * i;
        s..s + 3
    }

    /// All contact forces.
    pub fn forces(&self) -> Range<usize> {
        self.nv..self.nv + 3 * self.n_contacts
    }

    /// Slack `k`.
    pub fn slack(&self, k: usize) -> usize {
        self.nv + 3 * self.n_contacts + k
    }

    /// The physical variables (accelerations and forces), without slacks.
    pub fn physical(&self) -> Range<usize> {
        0..self.nv + 3 * self.n_contacts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_tile_the_vector_without_gaps() {
        let l = Layout::new(28, 4, 22);
        assert_eq!(l.n(), 28 + 12 + 22);
        assert_eq!(l.vdot(), 0..28);
        assert_eq!(l.force(0), 28..31);
        assert_eq!(l.force(3), 37..40);
        assert_eq!(l.forces(), 28..40);
        assert_eq!(l.slack(0), 40);
        assert_eq!(l.slack(21), 61);
        assert_eq!(l.without_slacks().n(), 40);
    }
}
