//! The `[dem]` parameters: defaults, DEM knobs and the cache key.

use super::*;

/// One default per parameter: the scene's defaults give exactly the DEM's defaults; the DEM
/// knobs reach the DEM; the key leaves out the run control, and only that.
#[test]
fn dem_params_defaults_knobs_and_key() {
    let d = SceneParams::default();
    assert_eq!(d.dem_params(), DemParams::default());
    let knobs = SceneParams {
        verlet_skin_fraction: Some(0.35),
        moment_law: Some(true),
        sleep_steps: Some(7),
        sleep_speed_m_per_s: Some(1e-4),
        active_zone_radius_m: Some(2e-3),
        sleep_displacement_m: Some(1e-9),
        ..SceneParams::default()
    };
    let dem = knobs.dem_params();
    assert_eq!(dem.sleep_displacement_m, Some(1e-9));
    assert_eq!(dem.verlet_skin_fraction, 0.35);
    assert!(dem.moment_law);
    assert_eq!(dem.sleep_steps, 7);
    assert_eq!(dem.sleep_speed_m_per_s, Some(1e-4));
    assert_eq!(dem.active_zone_radius_m, Some(2e-3));
    assert_ne!(knobs.key_value(), d.key_value());

    let key = d.key_value();
    let keys = key.as_object().unwrap();
    assert!(keys.contains_key("young_modulus_pa") && keys.contains_key("snapshot_count"));
    for k in [
        "checkpoint_interval_s",
        "stop_after_steps",
        "checkpoint_interval_steps",
        "max_estimated_wall_time_h",
    ] {
        assert!(!keys.contains_key(k), "{k} is run control, not in the key");
    }
    // Unset knobs stay out of the key (cached entries from before they existed stay valid).
    assert!(!keys.contains_key("moment_law") && !keys.contains_key("verlet_skin_fraction"));
    assert!(!keys.contains_key("sleep_displacement_m"));
    let run_only = SceneParams {
        run: RunControl {
            checkpoint_interval_s: 1.0,
            stop_after_steps: Some(3),
            checkpoint_interval_steps: 7,
            max_estimated_wall_time_h: 2.0,
        },
        ..SceneParams::default()
    };
    assert_eq!(run_only.key_value(), key);
    // Every field but the run control is in the key: as many keys as serialised fields.
    let all = serde_json::to_value(&d).unwrap();
    assert_eq!(keys.len() + 4, all.as_object().unwrap().len());
}
