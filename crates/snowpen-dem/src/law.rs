//! Contact laws. A law maps the kinematics of one active contact (normal, overlap, shear
//! increment, frame rotation) and its history to a force. Laws are static types implementing
//! [`ContactLaw`]; the solver is generic over the law, so the hot loop has no dynamic dispatch.

use crate::state::{ContactState, FLAG_ACTIVE, FLAG_BONDED, V3};

/// Kinematics of one active contact at time t, computed by the solver.
#[derive(Debug, Clone, Copy)]
pub struct ContactKinematics {
    /// Unit normal from body 1 to body 2.
    pub normal: V3,
    /// Normal overlap u_n [m] (positive when overlapping).
    pub overlap_m: f64,
    /// Shear displacement increment of body 2 relative to body 1 over the last step,
    /// projected on the tangent plane [m].
    pub shear_increment_m: V3,
    /// n_prev × n: first-order rotation of the contact frame since the last step.
    pub frame_rotation: V3,
    /// (dt/2)(n·(ω1+ω2)) n: twist rotation of the contact frame.
    pub twist_rotation: V3,
    /// Normal stiffness kn [N m⁻¹].
    pub normal_stiffness_n_m: f64,
    /// Shear stiffness ks [N m⁻¹].
    pub shear_stiffness_n_m: f64,
    /// Coulomb friction coefficient tan φ.
    pub friction_coefficient: f64,
}

/// What happened to a contact during one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum ContactEvent {
    /// Nothing notable.
    #[default]
    None = 0,
    /// A bond broke in tension; the interaction was deleted.
    TensionBreak = 1,
    /// A bond broke in shear; the contact continues as frictional.
    ShearBreak = 2,
    /// An unbonded contact separated and was deleted.
    Separated = 3,
}

/// Result of one evaluation.
#[derive(Debug, Clone, Copy, Default)]
pub struct LawOutput {
    /// Force on body 2 (minus the force on body 1) [N].
    pub force_n: V3,
    /// Event.
    pub event: ContactEvent,
    /// Normal force at the event (positive in compression) [N].
    pub event_normal_force_n: f64,
    /// Trial shear force magnitude at the event [N].
    pub event_shear_force_n: f64,
    /// Elastic energy stored in the contact after the evaluation [J].
    pub elastic_j: f64,
    /// Energy dissipated by sliding in this evaluation [J].
    pub friction_dissipated_j: f64,
    /// Elastic energy lost by rupture, deletion or normal-force zeroing [J].
    pub released_j: f64,
}

/// A contact law (static dispatch).
pub trait ContactLaw: Sync + Send {
    /// Evaluate one contact that the solver considers active (overlapping or bonded). The law
    /// may delete it (clear [`FLAG_ACTIVE`] and reset the state).
    fn evaluate(&self, k: &ContactKinematics, st: &mut ContactState) -> LawOutput;
}

#[inline]
fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// Yade's `Law2_ScGeom6D_CohFrictPhys_CohesionMoment` (2019 trunk semantics), fragile bonds,
/// moments off:
/// 1. Fn = kn (u_n − u_n^p) (positive in compression).
/// 2. If −Fn > a_n: delete the interaction (a bond breaking in tension, or an unbonded contact
///    going into tension: a_n = 0).
/// 3. Rotate the stored shear force with the contact frame: Fs ← Fs − Fs × (n_prev × n),
///    then Fs ← Fs − Fs × twist; elastic trial Fs ← Fs − ks Δu_s.
/// 4. Fs,max = max(0, a_s + Fn tan φ). If |Fs| > Fs,max: a bond breaks (a_n = a_s = 0,
///    Fs,max = max(0, Fn tan φ)); Fs is scaled to Fs,max; if Fn < 0 then Fn is set to 0.
/// 5. Force on body 2: Fn n + Fs.
///
/// Sliding dissipation is Yade's plastic work (F_trial − Fs)·Fs/ks; the elastic shear energy
/// lost when a bond ruptures, and the normal energy lost when Fn is zeroed, are booked as released.
///
/// With `keep_reference_after_break` (snowpen default, see
/// [`crate::DemParams::broken_bonds_keep_reference_overlap`]) a deleted bond keeps its reference
/// overlap max(u_n^p, 0): the pair, if it touches again, pushes only when pressed closer than at
/// bonding. Without it (strict Yade 2019), a bond created with an overlap repels with kn·u_n
/// as soon as it breaks, which injects energy into an initially overlapping packing.
#[derive(Debug, Clone, Copy, Default)]
pub struct CohesiveFrictional {
    /// Keep max(u_n^p, 0) on deleted contacts (see above).
    pub keep_reference_after_break: bool,
}

impl ContactLaw for CohesiveFrictional {
    // A contact deleted here stays in the list with flags = 0 until the next rebuild.
    #[inline(always)]
    fn evaluate(&self, k: &ContactKinematics, st: &mut ContactState) -> LawOutput {
        let kn = k.normal_stiffness_n_m;
        let ks = k.shear_stiffness_n_m;
        let half_inv_ks = if ks > 0.0 { 0.5 / ks } else { 0.0 };
        let mut fnorm = kn * (k.overlap_m - st.reference_overlap_m);
        let mut fs = v3(st.shear_force_n);
        let bonded = st.flags & FLAG_BONDED != 0;
        if -fnorm > st.normal_strength_n {
            let out = LawOutput {
                force_n: V3::zeros(),
                event: if bonded {
                    ContactEvent::TensionBreak
                } else {
                    ContactEvent::Separated
                },
                event_normal_force_n: fnorm,
                event_shear_force_n: fs.norm(),
                elastic_j: 0.0,
                friction_dissipated_j: 0.0,
                released_j: 0.5 * fnorm * fnorm / kn + fs.norm_squared() * half_inv_ks,
            };
            let keep = if self.keep_reference_after_break {
                st.reference_overlap_m.max(0.0)
            } else {
                0.0
            };
            *st = ContactState::default();
            st.reference_overlap_m = keep;
            return out;
        }
        fs -= fs.cross(&k.frame_rotation);
        fs -= fs.cross(&k.twist_rotation);
        let fs_before = fs.norm_squared();
        fs -= ks * k.shear_increment_m;
        let mut out = LawOutput::default();
        let mut fs_max = (st.shear_strength_n + fnorm * k.friction_coefficient).max(0.0);
        let fs2 = fs.norm_squared();
        if fs2 > fs_max * fs_max {
            let broke = bonded;
            if broke {
                out.event = ContactEvent::ShearBreak;
                out.event_normal_force_n = fnorm;
                out.event_shear_force_n = fs2.sqrt();
                st.flags &= !FLAG_BONDED;
                st.normal_strength_n = 0.0;
                st.shear_strength_n = 0.0;
                fs_max = (fnorm * k.friction_coefficient).max(0.0);
            }
            let norm = fs2.sqrt();
            let scale = if norm > 0.0 { fs_max / norm } else { 0.0 };
            // Plastic work (Yade): (F_trial − F_s)·F_s / ks = (1/scale − 1)|F_s|²/ks.
            let fs_new2 = fs_max * fs_max;
            out.friction_dissipated_j += if ks > 0.0 {
                (norm - fs_max) * fs_max / ks
            } else {
                0.0
            };
            if broke {
                out.released_j += ((fs_before - fs_new2) * half_inv_ks).max(0.0);
            }
            fs *= scale;
            if fnorm < 0.0 {
                out.released_j += 0.5 * fnorm * fnorm / kn;
                fnorm = 0.0;
            }
        }
        st.flags |= FLAG_ACTIVE;
        st.shear_force_n = fs.into();
        st.normal = k.normal.into();
        out.elastic_j = 0.5 * fnorm * fnorm / kn + fs.norm_squared() * half_inv_ks;
        out.force_n = fnorm * k.normal + fs;
        out
    }
}
