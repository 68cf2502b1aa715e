//! The naming pass (docs/config.md, "Renamed parameters"): a configuration with the old keys
//! parses to the same parameters, and the same cache keys, as one with the new keys.

use snowpen::cache::Stage;
use snowpen::config::{Config, RENAMED_KEYS};
use snowpen::stages::{dem, packing};

const OLD: &str = r#"
[packing]
d = 0.6

[dem]
friction = 0.3
probe_friction = 0.05
wall_friction = 0.25
gravity_m_s2 = 5.0
"#;

const NEW: &str = r#"
[packing]
deletion_rate = 0.6

[dem]
friction_coefficient = 0.3
probe_friction_coefficient = 0.05
wall_friction_coefficient = 0.25
gravity_m_per_s2 = [0.0, 0.0, -5.0]
"#;

#[test]
fn old_keys_parse_to_the_same_values_and_keys_as_the_new_ones() {
    let old = Config::from_toml_str(OLD).unwrap();
    let new = Config::from_toml_str(NEW).unwrap();
    let (po, pn) = (
        packing::params(&old).unwrap(),
        packing::params(&new).unwrap(),
    );
    assert_eq!(po, pn);
    assert_eq!(pn.deletion_rate, 0.6);
    assert_ne!(
        pn,
        packing::params(&Config::new()).unwrap(),
        "not the defaults"
    );
    let (dold, dnew) = (dem::params(&old).unwrap(), dem::params(&new).unwrap());
    assert_eq!(dold, dnew);
    assert_eq!(
        (
            dnew.friction_coefficient,
            dnew.probe_friction_coefficient,
            dnew.wall_friction_coefficient,
            dnew.gravity_m_per_s2,
        ),
        (0.3, 0.05, 0.25, [0.0, 0.0, -5.0])
    );
    // The DEM gets the same vector.
    let so = dem::from_params(dold).unwrap();
    let sn = dem::from_params(dnew).unwrap();
    assert_eq!(so.valid().dem().gravity_m_per_s2, [0.0, 0.0, -5.0]);
    assert_eq!(Stage::params(&so), Stage::params(&sn));
    // Every renamed key was exercised above.
    for (section, old_key, _) in RENAMED_KEYS {
        assert!(
            OLD.contains(&format!("\n{old_key} = ")) && OLD.contains(&format!("[{section}]")),
            "{section}.{old_key} not covered"
        );
    }
}

#[test]
fn old_and_new_name_together_are_refused_and_the_full_config_shows_new_names() {
    let both = Config::from_toml_str("[packing]\nd = 0.6\ndeletion_rate = 0.7\n").unwrap();
    let e = packing::params(&both).unwrap_err().to_string();
    assert!(
        e.contains("`packing.d` is the old name of `packing.deletion_rate`"),
        "{e}"
    );
    let full = snowpen::stages::full_config_toml(&Config::new()).unwrap();
    for (_, old_key, new_key) in RENAMED_KEYS {
        assert!(full.contains(&format!("\n{new_key} = ")), "{new_key}");
        assert!(!full.contains(&format!("\n{old_key} = ")), "{old_key}");
    }
}

/// The DEM's own parameters take their old names too (serde aliases), e.g. from a JSON file.
#[test]
fn dem_params_accept_their_old_names() {
    let old: snowpen_dem::DemParams = serde_json::from_str(
        r#"{"gravity_m_s2": [0.0, 0.0, -1.0], "watchdog_max_speed_m_s": 7.0, "sleep_speed_m_s": 0.5}"#,
    )
    .unwrap();
    let new: snowpen_dem::DemParams = serde_json::from_str(
        r#"{"gravity_m_per_s2": [0.0, 0.0, -1.0], "watchdog_max_speed_m_per_s": 7.0, "sleep_speed_m_per_s": 0.5}"#,
    )
    .unwrap();
    assert_eq!(old, new);
    assert_eq!(new.watchdog_max_speed_m_per_s, Some(7.0));
    assert_ne!(new, snowpen_dem::DemParams::default());
}
