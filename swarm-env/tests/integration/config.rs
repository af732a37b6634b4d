//! Config loading and every validation error (SPEC §1).

use swarm_env::{Config, ConfigError};

#[test]
fn default_is_table_1_and_valid() {
    let c = Config::default();
    c.validate().unwrap();
    assert_eq!((c.num_uavs, c.num_users, c.num_subcarriers), (3, 9, 3));
    assert_eq!((c.slots_per_episode, c.slot_s), (60, 1.0));
    assert_eq!(
        (c.area_x_m, c.area_y_m, c.ceiling_m),
        (1500.0, 1500.0, 100.0)
    );
    assert_eq!(
        (c.h_min_m, c.h_max_m, c.v_max_mps, c.a_max_mps2),
        (40.0, 100.0, 20.0, 5.0)
    );
    assert_eq!((c.d_min_m, c.gu_max_step_m, c.p_max_w), (25.0, 10.0, 1.0));
    assert_eq!((c.carrier_ghz, c.noise_dbm), (2.0, -107.0));
    assert_eq!(c.observation_len(), 37);
    // −107 dBm = 10^(−13.7) W.
    assert!((c.noise_w() / 10f64.powf(-13.7) - 1.0).abs() < 1e-12);
}

#[test]
fn toml_round_trip_and_partial_files() {
    let c = Config::default();
    let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
    assert_eq!(back, c);
    let partial =
        Config::from_toml_str("slots_per_episode = 40\n[obstruction]\nside_m = 200.0\n").unwrap();
    assert_eq!(partial.slots_per_episode, 40);
    assert_eq!(partial.obstruction.side_m, 200.0);
    assert_eq!(partial.obstruction.count, 2);
    assert_eq!(partial.num_users, 9);
    let rician = Config::from_toml_str("fading = \"rician\"\nrician_k_factor = 3.0\n").unwrap();
    assert_eq!(rician.fading, swarm_env::channel::FadingModel::Rician);
}

#[test]
fn unknown_fields_and_bad_types_are_parse_errors_naming_the_field() {
    let err = Config::from_toml_str("num_uav = 3\n").unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }));
    assert!(err.to_string().contains("num_uav"), "{err}");
    let err = Config::from_toml_str("num_uavs = \"three\"\n").unwrap_err();
    assert!(err.to_string().contains("num_uavs"), "{err}");
    let err = Config::from_toml_str("fading = \"nakagami\"\n").unwrap_err();
    assert!(err.to_string().contains("nakagami"), "{err}");
    let err = Config::from_toml_str("acceleration_energy = \"radial\"\n").unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("acceleration_energy") && text.contains("radial"),
        "{text}"
    );
    assert!(
        text.contains("full") && text.contains("tangential"),
        "{text}"
    );
}

#[test]
fn the_acceleration_reading_defaults_to_full_and_parses_both_names() {
    use swarm_env::AccelerationEnergy::{Full, Tangential};
    assert_eq!(Config::default().acceleration_energy, Full);
    for (name, reading) in [("full", Full), ("tangential", Tangential)] {
        let c = Config::from_toml_str(&format!("acceleration_energy = \"{name}\"\n")).unwrap();
        assert_eq!(c.acceleration_energy, reading);
        assert_eq!(reading.name(), name);
        assert!(c
            .to_toml_string()
            .contains(&format!("acceleration_energy = \"{name}\"")));
    }
}

#[test]
fn a_missing_file_names_the_path() {
    let err = Config::from_file("/nonexistent/swarm.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/swarm.toml"));
}

#[test]
fn a_file_with_a_bad_value_names_file_and_field() {
    let dir = std::env::temp_dir().join(format!("swarm-env-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, "v_max_mps = -1.0\n").unwrap();
    let err = Config::from_file(&path).unwrap_err();
    assert!(err.to_string().contains("v_max_mps"), "{err}");
    std::fs::write(&path, "v_max_mps = = 1\n").unwrap();
    let err = Config::from_file(&path).unwrap_err();
    assert!(err.to_string().contains("bad.toml"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

fn field_of(err: ConfigError) -> String {
    match err {
        ConfigError::Invalid { field, .. } => field,
        other => panic!("expected a field error, got {other}"),
    }
}

#[test]
fn every_validation_error_names_its_field() {
    type Mutation = fn(&mut Config);
    let cases: Vec<(Mutation, &str)> = vec![
        (|c| c.num_uavs = 0, "num_uavs"),
        (|c| c.num_users = 0, "num_users"),
        (|c| c.num_users = 70_000, "num_users"),
        (|c| c.num_subcarriers = 0, "num_subcarriers"),
        (|c| c.slots_per_episode = 0, "slots_per_episode"),
        (|c| c.slot_s = 0.0, "slot_s"),
        (|c| c.slot_s = f64::NAN, "slot_s"),
        (|c| c.area_x_m = -5.0, "area_x_m"),
        (|c| c.area_y_m = f64::INFINITY, "area_y_m"),
        (|c| c.ceiling_m = 0.0, "ceiling_m"),
        (|c| c.h_min_m = 20.0, "h_min_m"),
        (|c| c.h_max_m = 40.0, "h_max_m"),
        (|c| c.h_max_m = 120.0, "h_max_m"),
        (
            |c| {
                c.ceiling_m = 400.0;
                c.h_max_m = 350.0;
            },
            "h_max_m",
        ),
        (|c| c.v_max_mps = 0.0, "v_max_mps"),
        (|c| c.a_max_mps2 = -1.0, "a_max_mps2"),
        (|c| c.d_min_m = -1.0, "d_min_m"),
        (|c| c.gu_max_step_m = f64::NAN, "gu_max_step_m"),
        (|c| c.gu_max_step_m = 2000.0, "gu_max_step_m"),
        (|c| c.p_max_w = 0.0, "p_max_w"),
        (|c| c.carrier_ghz = 0.0, "carrier_ghz"),
        (|c| c.noise_dbm = f64::NAN, "noise_dbm"),
        (|c| c.rician_k_factor = -1.0, "rician_k_factor"),
        (
            |c| c.obstruction.count = usize::MAX / 2,
            "obstruction.count",
        ),
        (|c| c.obstruction.side_m = 0.0, "obstruction.side_m"),
        (|c| c.obstruction.side_m = 1600.0, "obstruction.side_m"),
        (
            |c| c.obstruction.extra_loss_db = -3.0,
            "obstruction.extra_loss_db",
        ),
        (
            |c| c.airframe.air_density_kg_m3 = 0.0,
            "airframe.air_density_kg_m3",
        ),
        (
            |c| c.airframe.rotor_disc_area_m2 = f64::NAN,
            "airframe.rotor_disc_area_m2",
        ),
        (
            |c| c.airframe.blade_drag_coefficient = -0.1,
            "airframe.blade_drag_coefficient",
        ),
        (
            |c| c.airframe.rotor_solidity = -0.1,
            "airframe.rotor_solidity",
        ),
        (
            |c| c.airframe.fuselage_flat_plate_m2 = -0.1,
            "airframe.fuselage_flat_plate_m2",
        ),
        (
            |c| c.airframe.thrust_coefficient = 0.0,
            "airframe.thrust_coefficient",
        ),
        (
            |c| c.airframe.induced_power_correction = -1.0,
            "airframe.induced_power_correction",
        ),
        (|c| c.airframe.mass_kg = 0.0, "airframe.mass_kg"),
        (|c| c.airframe.gravity_mps2 = 0.0, "airframe.gravity_mps2"),
        (|c| c.reward_scale = 0.0, "reward_scale"),
        (|c| c.fairness_exponent = -1.0, "fairness_exponent"),
        (
            |c| c.uav_initial_positions_m.pop().map(drop).unwrap(),
            "uav_initial_positions_m",
        ),
        (
            |c| c.uav_initial_positions_m[1] = [1600.0, 375.0, 60.0],
            "uav_initial_positions_m[1]",
        ),
        (
            |c| c.uav_initial_positions_m[0][2] = 30.0,
            "uav_initial_positions_m[0]",
        ),
        (
            |c| c.uav_initial_positions_m[2] = [380.0, 380.0, 60.0],
            "uav_initial_positions_m[2]",
        ),
    ];
    for (mutate, field) in cases {
        let mut c = Config::default();
        mutate(&mut c);
        let err = c.validate().unwrap_err();
        let message = err.to_string();
        assert!(message.contains(field), "{message}");
        assert_eq!(field_of(err), field);
        // Loading the same config from TOML gives the same error (NaN/inf aside, which TOML
        // writes as nan/inf and parses back).
        let text = toml::to_string(&c).unwrap();
        assert_eq!(field_of(Config::from_toml_str(&text).unwrap_err()), field);
    }
}

#[test]
fn zero_obstructed_areas_is_allowed() {
    let mut c = Config::default();
    c.obstruction.count = 0;
    c.validate().unwrap();
}

#[test]
fn with_counts_makes_valid_larger_scenarios() {
    for (m, k, n) in [(1, 1, 1), (3, 9, 3), (10, 100, 10), (16, 40, 2)] {
        let c = Config::with_counts(m, k, n);
        c.validate().unwrap();
        assert_eq!(c.observation_len(), 2 * k + 6 * m + 1);
    }
}

/// β = 1 (eq. 32) is not written, so the configuration text, and every hash of it, is the
/// same as before the option existed; any other β is written and read back.
#[test]
fn the_fairness_exponent_is_written_only_when_it_is_not_eq_32s() {
    let c = Config::default();
    assert_eq!(c.fairness_exponent, 1.0);
    assert!(!c.to_toml_string().contains("fairness_exponent"));
    let mut shaped = c.clone();
    shaped.fairness_exponent = 4.0;
    let text = shaped.to_toml_string();
    assert!(text.contains("fairness_exponent = 4.0"), "{text}");
    assert_eq!(Config::from_toml_str(&text).unwrap(), shaped);
    assert_eq!(
        Config::from_toml_str("fairness_exponent = 2.5\n")
            .unwrap()
            .fairness_exponent,
        2.5
    );
}

/// `fairness_reset`: `"episode"` (SPEC §4) is the default and is not written, so every
/// configuration's hash stands; `"never"` is written and read back; anything else is refused
/// naming the field.
#[test]
fn the_fairness_reset_round_trips_and_is_written_only_when_never() {
    use swarm_env::FairnessReset;
    let c = Config::default();
    assert_eq!(c.fairness_reset, FairnessReset::Episode);
    assert!(!c.to_toml_string().contains("fairness_reset"));
    let mut never = c.clone();
    never.fairness_reset = FairnessReset::Never;
    let text = never.to_toml_string();
    assert!(text.contains("fairness_reset = \"never\""), "{text}");
    assert_eq!(Config::from_toml_str(&text).unwrap(), never);
    assert_eq!(
        Config::from_toml_str("fairness_reset = \"episode\"\n").unwrap(),
        c
    );
    let message = Config::from_toml_str("fairness_reset = \"sometimes\"\n")
        .unwrap_err()
        .to_string();
    assert!(message.contains("fairness_reset"), "{message}");
}

/// `uav_start = "grid"`: ⌈√M⌉ columns, each UAV at its cell's centre at 60 m, the first row
/// at the bottom; not written at `"positions"` (every hash stands); with listed positions
/// too, or a grid too tight for d_min, a named error; the env starts its UAVs there.
#[test]
fn uav_start_grid_places_every_uav_at_its_cells_centre_and_conflicts_are_named() {
    use swarm_env::UavStart;
    assert!(!Config::default().to_toml_string().contains("uav_start"));
    let c = Config::from_toml_str(
        "num_uavs = 5\nnum_users = 15\narea_x_m = 3000.0\narea_y_m = 1000.0\n\
         uav_start = \"grid\"\nuav_initial_positions_m = []\n",
    )
    .unwrap();
    assert_eq!(c.uav_start, UavStart::Grid);
    // 5 UAVs: 3 columns of 1000 m, 2 rows of 500 m.
    let want = [
        [500.0, 250.0, 60.0],
        [1500.0, 250.0, 60.0],
        [2500.0, 250.0, 60.0],
        [500.0, 750.0, 60.0],
        [1500.0, 750.0, 60.0],
    ];
    assert_eq!(&*c.initial_positions_m(), &want);
    assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c);
    let mut env = swarm_env::SwarmEnv::new(c.clone()).unwrap();
    env.reset(1);
    let q: Vec<[f64; 3]> = env
        .uav_positions_m()
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    assert_eq!(q, want);

    let mut both = c.clone();
    both.uav_initial_positions_m = vec![[1.0, 1.0, 60.0]; 5];
    let e = both.validate().unwrap_err().to_string();
    assert!(
        e.contains("uav_initial_positions_m") && e.contains("must be empty"),
        "{e}"
    );
    let mut tight = c.clone();
    (tight.area_x_m, tight.area_y_m) = (60.0, 60.0);
    tight.obstruction.side_m = 10.0;
    let e = tight.validate().unwrap_err().to_string();
    assert!(
        e.contains("uav_start (grid position 1)") && e.contains("d_min"),
        "{e}"
    );
    let e = Config::from_toml_str("uav_start = \"ring\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("uav_start"), "{e}");
}
