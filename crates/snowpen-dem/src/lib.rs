//! Discrete-element core of snowpen: rigid clumps of spheres with Yade-compatible
//! cohesive-frictional contacts, planar walls and an analytic penetrometer probe.
//!
//! The crate knows nothing about voxels or snow. A caller builds a [`State`] (clumps with mass,
//! centre of mass, principal inertia and orientation given by the caller, member spheres,
//! walls, probe), creates bonds between chosen sphere pairs with [`State::add_bonds`], and
//! advances it with a [`Solver`] (which holds parameters and scratch buffers only). The state
//! serialises (serde, exact JSON) and a restarted run continues bit for bit.
//!
//! Physics (see `docs/dem.md`): Yade's `Law2_ScGeom6D_CohFrictPhys_CohesionMoment` (2019
//! semantics; bond moments optional, off by default), leap-frog with Cundall non-viscous
//! damping, symplectic-splitting free rotation of aspherical clumps, Verlet-skin cell-grid broad
//! phase, deterministic parallel reductions (same bits for any thread count), critical time step
//! and a watchdog that stops blow-ups with a diagnosis.
//!
//! Modules: [`state`] (the data), [`params`], [`law`] (contact laws), [`geometry`] (walls,
//! probe), [`periodic`] (lateral periodic cell), [`broadphase`], [`solver`] (the stepper),
//! [`testbed`] (synthetic scenes).
//!
//! # Assembling a scene (what the scene engineer does)
//! ```
//! use snowpen_dem::{BondSpec, ClumpSpec, DemParams, Probe, Solver, State, Wall};
//! # fn main() -> Result<(), snowpen_dem::DemError> {
//! let mut state = State::new();
//! // Two grains of two spheres each, touching across a neck (metres, kg, kg m²).
//! let r = 1e-4;
//! let m = 2.0 * 917.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
//! let inertia = [0.4 * m * r * r, 0.4 * m * r * r + 0.5 * m * r * r, 0.4 * m * r * r + 0.5 * m * r * r];
//! for (k, z) in [1.0e-4, 3.0e-4].iter().enumerate() {
//!     let spec = ClumpSpec::new(
//!         m,
//!         [0.0, 0.0, *z + 0.5 * r],
//!         inertia,
//!         vec![([0.0, 0.0, *z], r), ([0.0, 0.0, *z + r], r)],
//!     )
//!     // principal axes in world coordinates (axes[k] belongs to inertia[k])
//!     .with_principal_axes([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
//!     assert_eq!(state.add_clump(&spec)?, k as u32);
//! }
//! state.add_wall(Wall::fixed([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]))?;
//! // A bond between sphere 1 (top of grain 0) and sphere 2 (bottom of grain 1): σ·A/N [N].
//! let (sigma_pa, area_m2, n_pairs) = (1e6, 1e-9, 1.0);
//! let strength = sigma_pa * area_m2 / n_pairs;
//! state.add_bonds(&[BondSpec { sphere_a: 1, sphere_b: 2, normal_strength_n: strength, shear_strength_n: strength }])?;
//! state.set_probe(Probe::smp_like([0.0, 0.0, 6e-4], [0.0, 0.0, -0.02], 2.5e-4, 1e-3, 2e-5))?;
//! let params = DemParams::default().check()?;
//! let mut solver = Solver::new(&params);
//! let est = solver.prepare(&mut state)?; // fixes dt = safety × critical step
//! assert!(state.time_step_s <= est.critical_s);
//! solver.run(&mut state, 100)?;
//! let f = state.probe_force_n().unwrap();
//! assert!(f[2].is_finite());
//! let restored = State::from_json(&state.to_json()?)?;
//! assert_eq!(restored, state);
//! # Ok(()) }
//! ```
#![warn(missing_docs)]

pub mod broadphase;
pub mod error;
pub mod geometry;
pub mod law;
pub mod params;
pub mod periodic;
pub mod solver;
pub mod spec;
pub mod state;
pub mod testbed;

pub use error::DemError;
pub use geometry::{Probe, SurfacePoint, Wall};
pub use law::{CohesiveFrictional, ContactEvent, ContactKinematics, ContactLaw, LawOutput};
pub use params::{DemParams, ValidDemParams};
pub use periodic::PeriodicCell;
pub use solver::{
    free_rotation, KernelIsa, PhaseTimes, Solver, TimeStepEstimate, BODY_CHUNK, CONTACT_CHUNK,
    STIFFNESS_LEVELS,
};
pub use state::{
    BondBreak, BondSpec, BoundaryBody, BreakMode, ClumpSpec, Clumps, ContactList, ContactOutput,
    ContactState, EnergyBudget, ProbeSample, SleepState, Spheres, State, TimeStepChange,
    CHECKPOINT_FORMAT_VERSION, FLAG_ACTIVE, FLAG_BONDED, V3,
};

/// Version of the DEM stage outputs; bump when results change (4: the exact per-clump 6×6
/// time-step bound with weighted contacts, and the automatic step kept at safety × it).
pub const STAGE_VERSION: u32 = 4;
