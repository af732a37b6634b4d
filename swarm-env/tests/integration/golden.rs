//! The crate's formulas against the independent values of `shared/reference/golden.json`.

use std::path::{Path, PathBuf};
use std::process::Command;

use swarm_env::reference::{self, ReferenceFile};

fn golden_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/golden.json")
}

fn golden_text() -> String {
    let path = golden_path();
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

fn golden() -> ReferenceFile {
    serde_json::from_str(&golden_text()).expect("golden.json parses")
}

/// What the code meets, well inside golden.json's own tolerance of 1e-9 ([`reference::TOLERANCE`]):
/// the worst normalised error over every section is 4.98e-15 (propulsion energy, case 3; `cargo
/// run --example check_reference -p swarm-env --features reference -- ../shared/reference/golden.json`),
/// a few ulps from evaluating the same formulas in another order, so a bound of 1e-13 leaves 20×
/// room across CPUs and libm builds while catching any change of a formula (a perturbation of
/// 1e-12 fails it). This is the tolerance the README states.
const MET: f64 = 1e-13;

#[test]
fn every_section_of_golden_json_matches_to_1e_13() {
    let file = golden();
    // The file really has data in every section (a parse that dropped one would pass vacuously).
    assert!(!file.los_probability.is_empty());
    assert!(!file.path_loss_db.is_empty());
    assert!(!file.propulsion_energy_j.is_empty());
    assert!(!file.jain.is_empty());
    assert!(!file.slots.is_empty());
    let reports = reference::check(&file).expect("shapes fit");
    assert_eq!(reports.len(), 5);
    for r in &reports {
        assert!(r.values > 0, "{} compared nothing", r.section);
        assert!(
            r.passes() && r.worst_error <= MET,
            "{}: {:e} at {} (the tests' bound: {MET:e})",
            r.section,
            r.worst_error,
            r.worst_value
        );
    }
}

#[test]
fn a_perturbation_of_1e_12_breaks_the_tests_bound() {
    let mut value: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    // A path loss of about 100 dB: its normalised error is the relative one, 1e-12.
    let p = &mut value["path_loss_db"][0]["los_db"];
    *p = serde_json::json!(p.as_f64().unwrap() * (1.0 + 1e-12));
    let file: ReferenceFile = serde_json::from_value(value).unwrap();
    let reports = reference::check(&file).unwrap();
    let los = reports
        .iter()
        .find(|r| r.section == "path_loss_db")
        .unwrap();
    // Within golden.json's 1e-9, beyond what the code meets.
    assert!(los.passes());
    assert!(los.worst_error > MET, "{:e}", los.worst_error);
}

#[test]
fn a_perturbed_value_is_caught_and_named() {
    let mut value: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    let eta = &mut value["slots"][2]["eta"];
    *eta = serde_json::json!(eta.as_f64().unwrap() * (1.0 + 1e-6));
    let file: ReferenceFile = serde_json::from_value(value).unwrap();
    let reports = reference::check(&file).unwrap();
    let slots = reports.iter().find(|r| r.section == "slots").unwrap();
    assert!(!slots.passes());
    assert!(
        slots.worst_value.starts_with("case 2: eta"),
        "{}",
        slots.worst_value
    );
    assert!(reports
        .iter()
        .filter(|r| r.section != "slots")
        .all(|r| r.passes()));
}

#[test]
fn a_wrong_value_in_either_energy_reading_is_caught_and_named() {
    // (section, case, key): the tangential reading's keys and the full vector's.
    for (section, case, key) in [
        ("propulsion_energy_j", 4, "energy_j"),
        ("propulsion_energy_j", 4, "energy_j_full_accel"),
        ("propulsion_energy_j", 7, "energy_j_descent_recovers"),
        ("slots", 1, "swarm_energy_j"),
        ("slots", 1, "swarm_energy_j_full_accel"),
        ("slots", 3, "eta"),
        ("slots", 3, "eta_full_accel"),
    ] {
        let mut value: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
        let v = &mut value[section][case][key];
        *v = serde_json::json!(v.as_f64().unwrap() * (1.0 + 1e-6) + 1e-6);
        let file: ReferenceFile = serde_json::from_value(value).unwrap();
        let reports = reference::check(&file).unwrap();
        let bad = reports.iter().find(|r| r.section == section).unwrap();
        assert!(
            !bad.passes(),
            "{section}[{case}].{key} perturbed but passes"
        );
        let expected = format!("case {case}: {key} ");
        assert!(
            bad.worst_value.starts_with(&expected),
            "{section}[{case}].{key}: {}",
            bad.worst_value
        );
        assert!(reports
            .iter()
            .filter(|r| r.section != section)
            .all(|r| r.passes()));
    }
}

#[test]
fn a_file_without_the_full_vector_keys_is_refused() {
    let mut value: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    value["slots"][0]
        .as_object_mut()
        .unwrap()
        .remove("eta_full_accel");
    let err = serde_json::from_value::<ReferenceFile>(value).unwrap_err();
    assert!(err.to_string().contains("eta_full_accel"), "{err}");
}

#[test]
fn a_file_with_only_some_sections_is_checked() {
    let text = r#"{"jain": [{"x": [1.0, 1.0, 0.0], "jain": 0.6666666666666666}],
                   "los_probability": [{"d2d_m": 10.0, "h_m": 50.0, "p_los": 1.0}]}"#;
    let file: ReferenceFile = serde_json::from_str(text).unwrap();
    let reports = reference::check(&file).unwrap();
    let values: usize = reports.iter().map(|r| r.values).sum();
    assert_eq!(values, 2);
    assert!(reports.iter().all(|r| r.passes()));
}

#[test]
fn mismatched_slot_shapes_are_an_error_not_a_panic() {
    let mut value: serde_json::Value = serde_json::from_str(&golden_text()).unwrap();
    value["slots"][0]["power_w"].as_array_mut().unwrap().pop();
    let file: ReferenceFile = serde_json::from_value(value).unwrap();
    let err = reference::check(&file).unwrap_err();
    assert_eq!(err.case, 0);
}

/// The example binary that `cargo test` builds next to the test binaries.
fn check_reference_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap();
    let bin = profile_dir
        .join("examples")
        .join(format!("check_reference{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} not built (cargo test builds examples)",
        bin.display()
    );
    bin
}

#[test]
fn the_check_reference_example_passes_on_golden_and_fails_on_a_bad_file() {
    let bin = check_reference_binary();
    let ok = Command::new(&bin).arg(golden_path()).output().unwrap();
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    for section in [
        "los_probability",
        "path_loss_db",
        "propulsion_energy_j",
        "jain",
        "slots",
    ] {
        assert!(stdout.contains(section), "no line for {section}: {stdout}");
    }

    let dir = std::env::temp_dir().join(format!("swarm-env-golden-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"jain": [{"x": [1.0, 2.0], "jain": 0.5}]}"#).unwrap();
    let out = Command::new(&bin).arg(&bad).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAIL"));

    std::fs::write(&bad, "not json").unwrap();
    let out = Command::new(&bin).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(&bin)
        .arg(dir.join("missing.json"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.json"));
    std::fs::remove_dir_all(&dir).ok();
}
