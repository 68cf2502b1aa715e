//! What a caller builds a [`crate::State`] from: one clump ([`ClumpSpec`], for
//! [`crate::State::add_clump`]) and one cohesive bond between two spheres ([`BondSpec`]).

use nalgebra::{Matrix3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::state::V3;

/// A caller-created cohesive bond between two spheres of different clumps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BondSpec {
    /// First sphere index.
    pub sphere_a: u32,
    /// Second sphere index.
    pub sphere_b: u32,
    /// Tensile strength a_n [N] (e.g. σ·A/N).
    pub normal_strength_n: f64,
    /// Shear strength a_s [N] (e.g. τ·A/N).
    pub shear_strength_n: f64,
}

/// Description of one clump for [`State::add_clump`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClumpSpec {
    /// Mass [kg].
    pub mass_kg: f64,
    /// Centre of mass, world frame [m].
    pub center_of_mass_m: [f64; 3],
    /// Principal moments of inertia [kg m²].
    pub principal_inertia_kg_m2: [f64; 3],
    /// Orientation body → world (columns of its rotation matrix are the principal axes).
    pub orientation: UnitQuaternion<f64>,
    /// Member spheres: centre (world frame) [m] and radius [m].
    pub spheres: Vec<([f64; 3], f64)>,
    /// Initial velocity of the centre of mass [m s⁻¹].
    pub velocity_m_s: [f64; 3],
    /// Initial angular velocity (world) [rad s⁻¹].
    pub angular_velocity_rad_s: [f64; 3],
    /// Kinematic (prescribed motion) instead of dynamic.
    pub kinematic: bool,
}

impl ClumpSpec {
    /// A dynamic clump at rest with identity orientation.
    pub fn new(
        mass_kg: f64,
        center_of_mass_m: [f64; 3],
        principal_inertia_kg_m2: [f64; 3],
        spheres: Vec<([f64; 3], f64)>,
    ) -> Self {
        Self {
            mass_kg,
            center_of_mass_m,
            principal_inertia_kg_m2,
            orientation: UnitQuaternion::identity(),
            spheres,
            velocity_m_s: [0.0; 3],
            angular_velocity_rad_s: [0.0; 3],
            kinematic: false,
        }
    }

    /// A single sphere of density ρ as its own clump (m = 4/3πr³ρ, I = 2/5 m r²).
    pub fn sphere(center_m: [f64; 3], radius_m: f64, density_kg_m3: f64) -> Self {
        let m = 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3) * density_kg_m3;
        let i = 0.4 * m * radius_m * radius_m;
        Self::new(m, center_m, [i; 3], vec![(center_m, radius_m)])
    }

    /// Set the orientation from principal axes given as world-frame unit vectors
    /// (`axes[k]` is the axis of `principal_inertia_kg_m2[k]`). A left-handed set is made
    /// right-handed by flipping the third axis.
    pub fn with_principal_axes(mut self, axes: [[f64; 3]; 3]) -> Self {
        let a0 = V3::from(axes[0]);
        let a1 = V3::from(axes[1]);
        let mut a2 = V3::from(axes[2]);
        if a0.cross(&a1).dot(&a2) < 0.0 {
            a2 = -a2;
        }
        let m = Matrix3::from_columns(&[a0, a1, a2]);
        let rot = nalgebra::Rotation3::from_matrix(&m);
        self.orientation = UnitQuaternion::from_rotation_matrix(&rot);
        self
    }

    /// Set the initial velocity and angular velocity.
    pub fn with_velocity(mut self, v_m_s: [f64; 3], w_rad_s: [f64; 3]) -> Self {
        self.velocity_m_s = v_m_s;
        self.angular_velocity_rad_s = w_rad_s;
        self
    }

    /// Make the clump kinematic (moves at its prescribed velocity).
    pub fn kinematic(mut self) -> Self {
        self.kinematic = true;
        self
    }
}
