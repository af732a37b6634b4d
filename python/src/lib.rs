//! `swarmrl._core`: the Rust side of the Python package. The same `swarm-env` code the Rust
//! trainer steps (golden-checked), exposed with NumPy arrays in and out and every error a
//! Python exception naming its cause; the PettingZoo and Gymnasium faces are Python
//! (`swarmrl/__init__.py`) over these classes.
//!
//! Conventions: arrays are float64 (int64 for assignments), C-contiguous, in SI units. An
//! assignment entry is a GU index `0..K-1`, or `K` (the `MultiDiscrete` option) or `-1` for idle.

use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use std::f64::consts::{FRAC_PI_3, TAU};

use swarm_env::action::POWER_BUDGET_RELATIVE_TOLERANCE;
use swarm_env::energy::{propulsion_energy_j as energy_j, AccelerationEnergy, Airframe};
use swarm_env::policy::fair_margin_of;
use swarm_env::rate::{user_rates as rates_of, Allocation};
use swarm_env::{
    channel, AssignmentMask, Config, EpisodeMetrics, HeuristicPolicy, JointAction, Policy,
    RandomPolicy, SlotInfo, SwarmEnv, VecEnv as RustVecEnv,
};

fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

// ---------------------------------------------------------------------------------------------
// Configuration: a dict, a TOML file (a run file's [env] table, or env fields at top level) and
// keyword overrides, checked by the same code and with the same field-named errors as in Rust.

/// A Python value as TOML, for config field `key`.
fn to_toml(key: &str, value: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if let Ok(b) = value.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if value.is_instance_of::<PyInt>() {
        return value
            .extract::<i64>()
            .map(toml::Value::Integer)
            .map_err(|_| {
                value_error(format!(
                    "config field `{key}`: {value} does not fit a 64-bit integer"
                ))
            });
    }
    if value.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(value.extract()?));
    }
    if let Ok(s) = value.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_str()?.to_string()));
    }
    if let Ok(d) = value.cast::<PyDict>() {
        return Ok(toml::Value::Table(to_table(key, d)?));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        let items = value
            .try_iter()?
            .enumerate()
            .map(|(i, v)| to_toml(&format!("{key}[{i}]"), &v?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    // NumPy scalars and arrays: integers by __index__, reals by __float__, arrays as lists.
    if value.hasattr("tolist")? && value.hasattr("ndim")? {
        return to_toml(key, &value.call_method0("tolist")?);
    }
    if let Ok(i) = value.extract::<i64>() {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(x) = value.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    Err(PyTypeError::new_err(format!(
        "config field `{key}`: a {} is not a config value (a number, bool, str, list or dict)",
        value.get_type().name()?
    )))
}

fn to_table(prefix: &str, dict: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let mut table = toml::Table::new();
    for (k, v) in dict.iter() {
        let k: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err(format!("config keys must be str, got {k}")))?;
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        table.insert(k, to_toml(&path, &v)?);
    }
    Ok(table)
}

/// `overrides` over `base`, tables merged key by key.
fn merge(base: &mut toml::Table, overrides: toml::Table) {
    for (k, v) in overrides {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A TOML file with the files it `extends` merged under it, as the learner reads run files
/// (`run_config::extends`: the path relative to the file, tables merged, values replaced).
fn run_file(path: &std::path::Path, chain: &mut Vec<std::path::PathBuf>) -> PyResult<toml::Table> {
    let canonical = path.canonicalize().ok();
    if chain.iter().any(|p| p.canonicalize().ok() == canonical) {
        chain.push(path.to_path_buf());
        let names: Vec<String> = chain.iter().map(|p| p.display().to_string()).collect();
        return Err(value_error(format!("{}: is a cycle", names.join(" → "))));
    }
    chain.push(path.to_path_buf());
    let text = std::fs::read_to_string(path)
        .map_err(|e| value_error(format!("config file {}: {e}", path.display())))?;
    let mut table: toml::Table = toml::from_str(&text)
        .map_err(|e| value_error(format!("config file {}: {e}", path.display())))?;
    match table.remove("extends") {
        None => Ok(table),
        Some(toml::Value::String(base)) => {
            let mut merged = run_file(
                &path
                    .parent()
                    .unwrap_or(std::path::Path::new("."))
                    .join(base),
                chain,
            )?;
            merge(&mut merged, table);
            Ok(merged)
        }
        Some(other) => Err(value_error(format!(
            "config file {}: `extends` must be a file name in quotes, got {other}",
            path.display()
        ))),
    }
}

/// The scenario of `config` (None, a dict, or a path to a TOML file) with `overrides`.
fn config_of(
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Config> {
    let (mut table, origin) = match config {
        None => (toml::Table::new(), "the defaults".to_string()),
        Some(c) if c.is_none() => (toml::Table::new(), "the defaults".to_string()),
        Some(c) => match c.cast::<PyDict>() {
            Ok(d) => (to_table("", d)?, "the config dict".to_string()),
            Err(_) => {
                let path: std::path::PathBuf = c.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "config must be None, a dict or a path to a TOML file, got a {}",
                        c.get_type()
                            .name()
                            .map(|n| n.to_string())
                            .unwrap_or_default()
                    ))
                })?;
                let mut table = run_file(&path, &mut Vec::new())?;
                // A run file (deploy/default.toml): its [env] table is the scenario.
                if let Some(toml::Value::Table(env)) = table.remove("env") {
                    table = env;
                }
                (table, path.display().to_string())
            }
        },
    };
    let origin = match overrides {
        Some(o) if !o.is_empty() => {
            merge(&mut table, to_table("", o)?);
            format!("{origin} with keyword arguments")
        }
        _ => origin,
    };
    let parsed: Config = toml::Value::Table(table.clone())
        .try_into()
        .map_err(|e: toml::de::Error| value_error(parse_error(&table, &origin, &e)))?;
    parsed.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(parsed)
}

/// The error of a table that does not make a `Config`, naming the field: toml's value
/// deserializer says what is wrong (an unknown field names itself) but not where, so each
/// field is tried alone over the defaults, and a nested table's fields alone within it.
fn parse_error(table: &toml::Table, origin: &str, error: &toml::de::Error) -> String {
    fn alone(path: &[&str], value: &toml::Value) -> Result<Config, toml::de::Error> {
        let mut v = value.clone();
        for key in path.iter().rev() {
            let mut t = toml::Table::new();
            t.insert((*key).to_string(), v);
            v = toml::Value::Table(t);
        }
        v.try_into()
    }
    for (key, value) in table {
        if let Err(e) = alone(&[key], value) {
            if let toml::Value::Table(inner) = value {
                for (sub, v) in inner {
                    if let Err(e) = alone(&[key, sub], v) {
                        return format!("config field `{key}.{sub}` ({origin}): {}", e.message());
                    }
                }
            }
            return format!("config field `{key}` ({origin}): {}", e.message());
        }
    }
    format!("config ({origin}): {}", error.message())
}

fn toml_to_py<'py>(py: Python<'py>, value: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(x) => x.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(a) => {
            let list = PyList::empty(py);
            for v in a {
                list.append(toml_to_py(py, v)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(t) => {
            let dict = PyDict::new(py);
            for (k, v) in t {
                dict.set_item(k, toml_to_py(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// The resolved scenario as a dict of every field (what `config` and `overrides` give).
#[pyfunction]
#[pyo3(signature = (config=None, **overrides))]
fn resolve_config<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let c = config_of(config, overrides)?;
    let value = toml::Value::try_from(&c).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    toml_to_py(py, &value)
}

// ---------------------------------------------------------------------------------------------
// Actions: arrays into the preallocated `JointAction`, with or without repair.

/// An assignment entry as a choice: GU `a` for `0..k`, idle for `k` or -1, `None` otherwise.
fn decode_choice(a: i64, k: usize) -> Option<Option<usize>> {
    match usize::try_from(a) {
        Ok(u) if u < k => Some(Some(u)),
        Ok(u) if u == k => Some(None),
        _ if a == -1 => Some(None),
        _ => None,
    }
}

/// What `repair` changed in a joint action.
#[derive(Debug, Default, Clone, Copy)]
struct Repairs {
    /// Assignments of a GU already served in the slot, made idle (eq. 33).
    assignments_idled: u64,
    /// UAVs whose powers summed over p_max, scaled down to it.
    power_scaled: u64,
    /// Angles outside their ranges: an azimuth wrapped into [0, 2π), a polar angle clipped
    /// into [π/3, 2π/3] (eq. 17g's ranges; speeds over v_max the environment clips itself).
    angles_repaired: u64,
}

impl Repairs {
    fn add(&mut self, other: Repairs) {
        self.assignments_idled += other.assignments_idled;
        self.power_scaled += other.power_scaled;
        self.angles_repaired += other.angles_repaired;
    }

    /// The counts as `info["repairs"]` gives them.
    fn to_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("assignments_idled", self.assignments_idled)?;
        d.set_item("power_scaled", self.power_scaled)?;
        d.set_item("angles_repaired", self.angles_repaired)?;
        Ok(d)
    }
}

/// Shape of one env's action arrays.
#[derive(Debug, Clone, Copy)]
struct Dims {
    m: usize,
    n: usize,
    k: usize,
    p_max: f64,
}

impl Dims {
    fn of(c: &Config) -> Self {
        Self {
            m: c.num_uavs,
            n: c.num_subcarriers,
            k: c.num_users,
            p_max: c.p_max_w,
        }
    }
}

fn check_shape(name: &str, got: &[usize], expected: &[usize]) -> PyResult<()> {
    if got != expected {
        return Err(value_error(format!(
            "`{name}` has shape {got:?}, expected {expected:?}"
        )));
    }
    Ok(())
}

/// Writes one env's arrays into `action`; `env` prefixes messages in a batch.
#[allow(clippy::too_many_arguments)]
fn fill_action(
    d: Dims,
    env: Option<usize>,
    assignment: ArrayView2<'_, i64>,
    power_w: ArrayView2<'_, f64>,
    speed: ArrayView1<'_, f64>,
    azimuth: ArrayView1<'_, f64>,
    polar: ArrayView1<'_, f64>,
    action: &mut JointAction,
    repair: Option<(&mut AssignmentMask, &mut Repairs)>,
) -> PyResult<()> {
    let at = |m: usize, n: usize| match env {
        Some(e) => format!("env {e}, uav_{m}, subcarrier {n}"),
        None => format!("uav_{m}, subcarrier {n}"),
    };
    let mut repair = repair;
    if let Some((mask, _)) = repair.as_mut() {
        mask.clear();
    }
    for (m, uav) in action.uavs.iter_mut().enumerate() {
        for n in 0..d.n {
            let a = assignment[[m, n]];
            let choice = decode_choice(a, d.k).ok_or_else(|| {
                value_error(format!(
                    "{}: assignment {a} is not a GU (0..{}) or idle ({} or -1)",
                    at(m, n),
                    d.k - 1,
                    d.k
                ))
            })?;
            uav.assignment[n] = match (&mut repair, choice) {
                (Some((mask, r)), Some(u)) if !mask.is_available(u) => {
                    r.assignments_idled += 1;
                    None
                }
                (Some((mask, _)), c) => {
                    mask.choose(c).expect("checked available");
                    c
                }
                (None, c) => c,
            };
            uav.power_w[n] = power_w[[m, n]];
        }
        if let Some((_, r)) = repair.as_mut() {
            let total: f64 = uav.power_w.iter().sum();
            if total.is_finite()
                && uav.power_w.iter().all(|&p| p >= 0.0)
                && total > d.p_max * (1.0 + POWER_BUDGET_RELATIVE_TOLERANCE)
            {
                let scale = d.p_max / total;
                uav.power_w.iter_mut().for_each(|p| *p *= scale);
                r.power_scaled += 1;
            }
        }
        uav.speed_mps = speed[m];
        uav.azimuth_rad = azimuth[m];
        uav.polar_rad = polar[m];
        if let Some((_, r)) = repair.as_mut() {
            // Only finite angles: a NaN is not an action to repair, and is refused.
            if uav.azimuth_rad.is_finite() && !(0.0..TAU).contains(&uav.azimuth_rad) {
                // rem_euclid can round up to TAU itself for a tiny negative angle.
                let wrapped = uav.azimuth_rad.rem_euclid(TAU);
                uav.azimuth_rad = if wrapped < TAU { wrapped } else { 0.0 };
                r.angles_repaired += 1;
            }
            if uav.polar_rad.is_finite() && !(FRAC_PI_3..=2.0 * FRAC_PI_3).contains(&uav.polar_rad)
            {
                uav.polar_rad = uav.polar_rad.clamp(FRAC_PI_3, 2.0 * FRAC_PI_3);
                r.angles_repaired += 1;
            }
        }
    }
    Ok(())
}

/// One env's five arrays, shape-checked, into `action` (see [`fill_action`]).
#[allow(clippy::too_many_arguments)]
fn fill_checked_action(
    d: Dims,
    assignment: &PyReadonlyArray2<'_, i64>,
    power_w: &PyReadonlyArray2<'_, f64>,
    speed_mps: &PyReadonlyArray1<'_, f64>,
    azimuth_rad: &PyReadonlyArray1<'_, f64>,
    polar_rad: &PyReadonlyArray1<'_, f64>,
    action: &mut JointAction,
    repair: Option<(&mut AssignmentMask, &mut Repairs)>,
) -> PyResult<()> {
    check_shape("assignment", assignment.shape(), &[d.m, d.n])?;
    check_shape("power_w", power_w.shape(), &[d.m, d.n])?;
    check_shape("speed_mps", speed_mps.shape(), &[d.m])?;
    check_shape("azimuth_rad", azimuth_rad.shape(), &[d.m])?;
    check_shape("polar_rad", polar_rad.shape(), &[d.m])?;
    fill_action(
        d,
        None,
        assignment.as_array(),
        power_w.as_array(),
        speed_mps.as_array(),
        azimuth_rad.as_array(),
        polar_rad.as_array(),
        action,
        repair,
    )
}

fn metrics_dict<'py>(py: Python<'py>, m: &EpisodeMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, value) in m.named_values() {
        d.set_item(name, value)?;
    }
    d.set_item("slots", m.slots)?;
    Ok(d)
}

fn info_dict<'py>(py: Python<'py>, info: &SlotInfo, r: Repairs) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("slot", info.slot)?;
    d.set_item("user_rates", PyArray1::from_slice(py, &info.user_rates))?;
    d.set_item("sum_rate", info.sum_rate)?;
    d.set_item("fairness", info.fairness)?;
    d.set_item("uav_energy_j", PyArray1::from_slice(py, &info.uav_energy_j))?;
    d.set_item("energy_j", info.energy_j)?;
    d.set_item("eta", info.eta)?;
    d.set_item("reward", info.reward)?;
    let interventions = PyList::empty(py);
    for i in &info.interventions {
        let e = PyDict::new(py);
        e.set_item("speed_clipped", i.speed_clipped)?;
        e.set_item("accel_clipped", i.accel_clipped)?;
        e.set_item("box_clipped", i.box_clipped)?;
        e.set_item("separation_halved", i.separation_halved)?;
        e.set_item("separation_stopped", i.separation_stopped)?;
        interventions.append(e)?;
    }
    d.set_item("interventions", interventions)?;
    d.set_item("obstructed", PyArray1::from_slice(py, &info.obstructed))?;
    d.set_item("repairs", r.to_dict(py)?)?;
    Ok(d)
}

fn scenario_dict<'py>(py: Python<'py>, c: &Config) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("num_uavs", c.num_uavs)?;
    d.set_item("num_users", c.num_users)?;
    d.set_item("num_subcarriers", c.num_subcarriers)?;
    d.set_item("slots_per_episode", c.slots_per_episode)?;
    d.set_item("observation_len", c.observation_len())?;
    d.set_item("p_max_w", c.p_max_w)?;
    d.set_item("v_max_mps", c.v_max_mps)?;
    d.set_item("observation_extras", c.observation_extras)?;
    // The bounds of every observation entry (SPEC §6), for the observation space.
    let (low, high) = swarm_env::observation::observation_bounds(c);
    d.set_item("observation_low", PyArray1::from_vec(py, low))?;
    d.set_item("observation_high", PyArray1::from_vec(py, high))?;
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// One environment.

/// One environment of the scenario (SPEC §1–6). `step` takes the joint action as arrays and
/// returns (reward, done); the observation is the array `observation()`, updated in place.
#[pyclass(module = "swarmrl._core")]
struct Env {
    env: SwarmEnv,
    dims: Dims,
    action: JointAction,
    observation: Vec<f64>,
    repair: bool,
    mask: AssignmentMask,
    repairs: Repairs,
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (config=None, overrides=None, repair=false))]
    fn new(
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
        repair: bool,
    ) -> PyResult<Self> {
        let c = config_of(config, overrides)?;
        let env = SwarmEnv::new(c.clone()).map_err(|e| value_error(e.to_string()))?;
        Ok(Self {
            dims: Dims::of(&c),
            action: JointAction::idle(&c),
            observation: vec![0.0; c.observation_len()],
            mask: AssignmentMask::new(c.num_users),
            env,
            repair,
            repairs: Repairs::default(),
        })
    }

    /// The scenario's sizes and limits.
    fn scenario<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        scenario_dict(py, self.env.config())
    }

    /// The whole configuration as TOML text.
    fn config_toml(&self) -> String {
        self.env.config().to_toml_string()
    }

    /// Starts an episode with environment seed `seed`.
    fn reset(&mut self, seed: u64) {
        self.observation.copy_from_slice(self.env.reset(seed));
        self.repairs = Repairs::default();
    }

    /// The current observation, a float64 array of length D that later calls overwrite.
    fn observation<'py>(slf: Bound<'py, Self>) -> Bound<'py, PyArray1<f64>> {
        let view = {
            let this = slf.borrow();
            // SAFETY: `observation` is allocated once in `new` and never resized; the array
            // keeps `slf` alive as its base.
            unsafe { ArrayView1::from_shape_ptr(this.observation.len(), this.observation.as_ptr()) }
        };
        // SAFETY: see above.
        let array = unsafe { PyArray1::borrow_from_array(&view, slf.into_any()) };
        let _ = array.call_method1("setflags", (false,));
        array
    }

    /// Steps one slot: `assignment` int64 [M, N], `power_w` [M, N], `speed_mps`,
    /// `azimuth_rad`, `polar_rad` [M]. Returns (reward, done). An invalid action raises
    /// ValueError and changes nothing.
    fn step(
        &mut self,
        assignment: PyReadonlyArray2<'_, i64>,
        power_w: PyReadonlyArray2<'_, f64>,
        speed_mps: PyReadonlyArray1<'_, f64>,
        azimuth_rad: PyReadonlyArray1<'_, f64>,
        polar_rad: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<(f64, bool)> {
        let mut repairs = Repairs::default();
        fill_checked_action(
            self.dims,
            &assignment,
            &power_w,
            &speed_mps,
            &azimuth_rad,
            &polar_rad,
            &mut self.action,
            self.repair.then_some((&mut self.mask, &mut repairs)),
        )?;
        let t = self
            .env
            .step(&self.action)
            .map_err(|e| value_error(e.to_string()))?;
        let (reward, done) = (t.reward, t.done);
        self.observation.copy_from_slice(t.observation);
        self.repairs = repairs;
        Ok((reward, done))
    }

    /// What happened in the last slot: rates, fairness, energy, η, interventions, repairs.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        info_dict(py, self.env.info(), self.repairs)
    }

    /// Steps `slots` slots with the action of the last `step` in one call, resetting with
    /// `seed` when an episode ends; returns the summed reward. For measuring what the Python
    /// boundary costs per step (benchmarks), not for learning.
    fn step_repeat(&mut self, py: Python<'_>, slots: usize, seed: u64) -> PyResult<f64> {
        let (env, action) = (&mut self.env, &self.action);
        py.detach(|| {
            let mut total = 0.0;
            for _ in 0..slots {
                let t = env.step(action)?;
                total += t.reward;
                if t.done {
                    env.reset(seed);
                }
            }
            Ok::<f64, swarm_env::StepError>(total)
        })
        .map_err(|e| value_error(e.to_string()))
    }

    /// The current episode's metrics so far (return, fairness, energy, ...).
    fn episode_metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        metrics_dict(py, &self.env.episode_metrics())
    }

    /// Slots simulated in this episode.
    #[getter]
    fn slot(&self) -> usize {
        self.env.slot()
    }

    /// UAV positions (m), [M, 3].
    fn uav_positions_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<Vec<f64>> = self
            .env
            .uav_positions_m()
            .iter()
            .map(|p| vec![p.x, p.y, p.z])
            .collect();
        PyArray2::from_vec2(py, &rows).expect("rows of 3")
    }

    /// GU positions (m), [K, 2].
    fn user_positions_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<Vec<f64>> = self
            .env
            .user_positions_m()
            .iter()
            .map(|p| p.to_vec())
            .collect();
        PyArray2::from_vec2(py, &rows).expect("rows of 2")
    }
}

// ---------------------------------------------------------------------------------------------
// E environments at once.

/// E environments of one scenario with derived seeds and same-step autoreset. Observations,
/// rewards, dones and final observations are NumPy views of Rust's own buffers (no copies
/// into Python), overwritten by every `step` (the observations gathered there from the envs).
#[pyclass(module = "swarmrl._core")]
struct VecEnv {
    inner: RustVecEnv,
    dims: Dims,
    actions: Vec<JointAction>,
    repair: bool,
    mask: AssignmentMask,
    repairs: Vec<Repairs>,
}

/// A read-only NumPy view of `len` elements at `ptr`, shaped `shape`, kept alive by `owner`.
///
/// # Safety
/// `ptr` must point into a buffer of `owner` that is never reallocated.
unsafe fn view<'py, T: numpy::Element>(
    owner: Bound<'py, PyAny>,
    ptr: *const T,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let len: usize = shape.iter().product();
    let flat = ArrayView1::from_shape_ptr(len, ptr);
    let array = PyArray1::borrow_from_array(&flat, owner);
    let array = array.reshape(shape.to_vec())?.into_any();
    array.call_method1("setflags", (false,))?;
    Ok(array)
}

/// An episode that ended in a `VecEnv.step`: (env index, episode number, seed, metrics).
type Finished<'py> = (usize, u64, u64, Bound<'py, PyDict>);

/// Refuses an E that would not fit in memory (an allocation failure aborts the interpreter).
/// The estimate is generous: the env state's per-UAV, per-GU and per-pair arrays, the
/// observation buffers and a fixed overhead, per env.
fn check_memory(num_envs: usize, c: &Config) -> PyResult<()> {
    let (m, k, n, d) = (
        c.num_uavs as f64,
        c.num_users as f64,
        c.num_subcarriers as f64,
        c.observation_len() as f64,
    );
    let per_env = 8.0 * (4.0 * d + 4.0 * m * k + 6.0 * m * n + 8.0 * k + 16.0 * m) + 4096.0;
    let need = per_env * num_envs as f64;
    let available = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::INFINITY, |kib| kib * 1024.0);
    let gib = |b: f64| b / f64::from(1u32 << 30);
    if need > available.min(1e15) {
        return Err(value_error(format!(
            "num_envs = {num_envs} would need about {:.1} GiB ({:.0} KiB per env), more than \
             the {:.1} GiB this machine has available",
            gib(need),
            per_env / 1024.0,
            gib(available.min(1e15))
        )));
    }
    Ok(())
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (num_envs, config=None, overrides=None, seed=0, repair=false))]
    fn new(
        num_envs: usize,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
        seed: u64,
        repair: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        let c = config_of(config, overrides)?;
        check_memory(num_envs, &c)?;
        let inner = RustVecEnv::new(&c, num_envs, seed).map_err(|e| value_error(e.to_string()))?;
        Ok(Self {
            inner,
            dims: Dims::of(&c),
            actions: vec![JointAction::idle(&c); num_envs],
            repair,
            mask: AssignmentMask::new(c.num_users),
            repairs: vec![Repairs::default(); num_envs],
        })
    }

    /// The scenario's sizes and limits.
    fn scenario<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        scenario_dict(py, self.inner.envs()[0].config())
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// [E, D] observations: a read-only view every `step` overwrites (a finished env shows
    /// its next episode's first observation). The shard's buffer is gathered here, and again
    /// by every call that changes the envs (`step`, `step_repeat`, `reseed`).
    fn observations<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let (ptr, e, d) = {
            let mut s = slf.borrow_mut();
            let o = s.inner.gather_observations();
            let ptr = o.as_ptr();
            (ptr, s.inner.num_envs(), s.inner.observation_len())
        };
        // SAFETY: VecEnv allocates its buffers once and never resizes them.
        unsafe { view(slf.into_any(), ptr, &[e, d]) }
    }

    /// [E, D]: row i is the last observation of env i's episode if it ended in the last step.
    fn final_observations<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let (ptr, e, d) = {
            let s = slf.borrow();
            let o = s.inner.final_observations();
            (o.as_ptr(), s.inner.num_envs(), s.inner.observation_len())
        };
        // SAFETY: as for `observations`.
        unsafe { view(slf.into_any(), ptr, &[e, d]) }
    }

    /// [E] rewards of the last step (a view).
    fn rewards<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let (ptr, e) = {
            let s = slf.borrow();
            (s.inner.rewards().as_ptr(), s.inner.num_envs())
        };
        // SAFETY: as for `observations`.
        unsafe { view(slf.into_any(), ptr, &[e]) }
    }

    /// [E] bools: episodes that ended (time limit) in the last step (a view).
    fn dones<'py>(slf: Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let (ptr, e) = {
            let s = slf.borrow();
            (s.inner.dones().as_ptr(), s.inner.num_envs())
        };
        // SAFETY: as for `observations`.
        unsafe { view(slf.into_any(), ptr, &[e]) }
    }

    /// Steps every env: `assignment` int64 [E, M, N], `power_w` [E, M, N], `speed_mps`,
    /// `azimuth_rad`, `polar_rad` [E, M]. Results are in the views; returns the episodes that
    /// ended as (env index, episode number, seed, metrics dict). An invalid action anywhere
    /// raises ValueError naming the env, and no env is stepped.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        assignment: PyReadonlyArray3<'py, i64>,
        power_w: PyReadonlyArray3<'py, f64>,
        speed_mps: PyReadonlyArray2<'py, f64>,
        azimuth_rad: PyReadonlyArray2<'py, f64>,
        polar_rad: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Vec<Finished<'py>>> {
        let d = self.dims;
        let e = self.inner.num_envs();
        check_shape("assignment", assignment.shape(), &[e, d.m, d.n])?;
        check_shape("power_w", power_w.shape(), &[e, d.m, d.n])?;
        check_shape("speed_mps", speed_mps.shape(), &[e, d.m])?;
        check_shape("azimuth_rad", azimuth_rad.shape(), &[e, d.m])?;
        check_shape("polar_rad", polar_rad.shape(), &[e, d.m])?;
        let (a, p) = (assignment.as_array(), power_w.as_array());
        let (s, az, po) = (
            speed_mps.as_array(),
            azimuth_rad.as_array(),
            polar_rad.as_array(),
        );
        for (i, action) in self.actions.iter_mut().enumerate() {
            let mut repairs = Repairs::default();
            fill_action(
                d,
                Some(i),
                a.index_axis(numpy::ndarray::Axis(0), i),
                p.index_axis(numpy::ndarray::Axis(0), i),
                s.index_axis(numpy::ndarray::Axis(0), i),
                az.index_axis(numpy::ndarray::Axis(0), i),
                po.index_axis(numpy::ndarray::Axis(0), i),
                action,
                self.repair.then_some((&mut self.mask, &mut repairs)),
            )?;
            self.repairs[i] = repairs;
        }
        let step = self
            .inner
            .step(&self.actions)
            .map_err(|e| value_error(e.to_string()))?;
        let finished = step
            .finished
            .iter()
            .map(|f| {
                Ok((
                    f.env_index,
                    f.episode,
                    f.seed,
                    metrics_dict(py, &f.metrics)?,
                ))
            })
            .collect();
        self.inner.gather_observations();
        finished
    }

    /// Steps every env `steps` times with the actions of the last `step`, in one call (for
    /// measuring the Python boundary's share; see `Env.step_repeat`).
    fn step_repeat(&mut self, py: Python<'_>, steps: usize) -> PyResult<()> {
        let (inner, actions) = (&mut self.inner, &self.actions);
        py.detach(|| {
            for _ in 0..steps {
                inner.step(actions)?;
            }
            inner.gather_observations();
            Ok::<(), swarm_env::vec_env::VecStepError>(())
        })
        .map_err(|e| value_error(e.to_string()))
    }

    /// Switches to the seed stream of `seed` (envs at slot 0 restart with its first seeds).
    fn reseed(&mut self, seed: u64) {
        self.inner.reseed(seed);
        self.inner.gather_observations();
    }

    /// Episodes finished so far by each env.
    fn episodes(&self) -> Vec<u64> {
        self.inner.episodes().to_vec()
    }

    /// What happened in env `index`'s last slot (a dict, as `Env.info`).
    fn info<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let env = self.inner.envs().get(index).ok_or_else(|| {
            value_error(format!(
                "env {index} does not exist (num_envs = {})",
                self.inner.num_envs()
            ))
        })?;
        info_dict(py, env.info(), self.repairs[index])
    }
}

// ---------------------------------------------------------------------------------------------
// The non-learning policies and evaluation.

const POLICY_NAMES: &str = "random, heuristic, heuristic-loiter, heuristic-fair[:MARGIN]";

/// `heuristic-fair` (margin `DEFAULT_HOLD_BACK_MARGIN`) or `heuristic-fair:MARGIN`: the margin,
/// or `None` for another name (swarm-env's `fair_margin_of`, as `eval --policy` reads it).
fn fair_margin(name: &str) -> PyResult<Option<f64>> {
    fair_margin_of(name)
        .transpose()
        .map_err(|e| value_error(format!("policy {name:?}: {e}")))
}

fn policy_of(name: &str, c: &Config, seed: u64) -> PyResult<Box<dyn Policy + Send + Sync>> {
    if let Some(margin) = fair_margin(name)? {
        let p = HeuristicPolicy::fair(c, margin)
            .map_err(|e| value_error(format!("policy {name:?}: {e}")))?;
        return Ok(Box::new(p));
    }
    Ok(match name {
        "random" => Box::new(RandomPolicy::new(c, seed)),
        "heuristic" => Box::new(HeuristicPolicy::new(c)),
        "heuristic-loiter" => Box::new(HeuristicPolicy::loiter(c)),
        other => {
            return Err(value_error(format!(
                "unknown policy {other:?} ({POLICY_NAMES})"
            )))
        }
    })
}

/// A non-learning policy of the Rust crate: `random` (uniform over valid actions),
/// `heuristic` (k-means coverage, best-SINR assignment, hovering), `heuristic-loiter`, or
/// `heuristic-fair[:MARGIN]` (loiter holding back every GU served more than (1 + MARGIN) × the
/// mean share; it reads the shares from the observation, so it needs
/// `observation_extras = True`).
#[pyclass(module = "swarmrl._core", name = "Policy")]
struct PyPolicy {
    policy: Box<dyn Policy + Send + Sync>,
    config: Config,
    action: JointAction,
}

/// One joint action as arrays: (assignment [M, N] with K for idle, power_w [M, N], speed_mps,
/// azimuth_rad, polar_rad [M]).
type ActionArrays = (Vec<Vec<i64>>, Vec<Vec<f64>>, Vec<f64>, Vec<f64>, Vec<f64>);

fn arrays_of(a: &JointAction, k: usize) -> ActionArrays {
    (
        a.uavs
            .iter()
            .map(|u| {
                u.assignment
                    .iter()
                    .map(|c| c.map_or(k as i64, |g| g as i64))
                    .collect()
            })
            .collect(),
        a.uavs.iter().map(|u| u.power_w.clone()).collect(),
        a.uavs.iter().map(|u| u.speed_mps).collect(),
        a.uavs.iter().map(|u| u.azimuth_rad).collect(),
        a.uavs.iter().map(|u| u.polar_rad).collect(),
    )
}

#[pymethods]
impl PyPolicy {
    #[new]
    #[pyo3(signature = (name, config=None, overrides=None, seed=0))]
    fn new(
        name: &str,
        config: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
        seed: u64,
    ) -> PyResult<Self> {
        let c = config_of(config, overrides)?;
        Ok(Self {
            policy: policy_of(name, &c, seed)?,
            action: JointAction::idle(&c),
            config: c,
        })
    }

    /// Starts a new episode (fixes the policy's randomness for it).
    fn reset(&mut self, seed: u64) {
        self.policy.reset(seed);
    }

    /// The joint action for one observation (length D), as arrays.
    fn act(&mut self, observation: PyReadonlyArray1<'_, f64>) -> PyResult<ActionArrays> {
        let d = self.config.observation_len();
        check_shape("observation", observation.shape(), &[d])?;
        let obs = observation
            .as_slice()
            .map_err(|e| value_error(e.to_string()))?;
        if obs.iter().any(|x| !x.is_finite()) {
            return Err(value_error("observation holds a non-finite value"));
        }
        self.policy.act(obs, &mut self.action);
        Ok(arrays_of(&self.action, self.config.num_users))
    }
}

/// Runs policy `policy` (random, heuristic, heuristic-loiter, heuristic-fair[:MARGIN]) for
/// `episodes` episodes on the evaluation seeds of `seed`, as `eval` does (heuristic-fair turns
/// the observation extras on, which changes nothing else); returns {metric: {mean, std, min, max}},
/// the per-episode metrics under "episodes", each episode's R̄_k(T) under "final_rates" and
/// `fairness_carried` (SPEC §8) as {value, ci95_low, ci95_high, std_error, resamples}.
#[pyfunction]
#[pyo3(signature = (policy, episodes=100, seed=0, config=None, **overrides))]
fn evaluate<'py>(
    py: Python<'py>,
    policy: &str,
    episodes: usize,
    seed: u64,
    config: Option<&Bound<'py, PyAny>>,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    const MAX_EPISODES: usize = 1_000_000;
    if episodes > MAX_EPISODES {
        return Err(value_error(format!(
            "episodes = {episodes}: at most {MAX_EPISODES} per evaluation"
        )));
    }
    let mut c = config_of(config, overrides)?;
    if fair_margin(policy)?.is_some() {
        c.observation_extras = true;
    }
    let mut p = policy_of(policy, &c, seed)?;
    let e = py
        .detach(|| swarm_env::evaluate(p.as_mut(), &c, episodes, seed))
        .map_err(|e| value_error(e.to_string()))?;
    evaluation_dict(py, &e)
}

/// An evaluation as the dict `evaluate` returns.
fn evaluation_dict<'py>(
    py: Python<'py>,
    e: &swarm_env::Evaluation,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    for s in &e.summary {
        let d = PyDict::new(py);
        d.set_item("mean", s.mean)?;
        d.set_item("std", s.std)?;
        d.set_item("min", s.min)?;
        d.set_item("max", s.max)?;
        out.set_item(s.name, d)?;
    }
    let per = PyList::empty(py);
    for m in &e.episodes {
        per.append(metrics_dict(py, m)?)?;
    }
    out.set_item("episodes", per)?;
    let carried = PyDict::new(py);
    carried.set_item("value", e.fairness_carried.value)?;
    carried.set_item("ci95_low", e.fairness_carried.ci95_low)?;
    carried.set_item("ci95_high", e.fairness_carried.ci95_high)?;
    carried.set_item("std_error", e.fairness_carried.std_error)?;
    carried.set_item("resamples", e.fairness_carried.resamples)?;
    out.set_item("fairness_carried", carried)?;
    out.set_item("final_rates", e.final_rates.clone())?;
    Ok(out)
}

/// A Python callable as a swarm-env [`Policy`]: `act(observation)` returns the joint action
/// as the five arrays of `Policy.act` (the Python side converts other forms), `reset(seed)`
/// (optional) starts an episode. A Python error stops the evaluation: it is kept, and the slot's
/// action made one the environment refuses (a NaN speed), so `evaluate` returns at once.
struct CallablePolicy<'py> {
    act: Bound<'py, PyAny>,
    reset: Option<Bound<'py, PyAny>>,
    dims: Dims,
    repair: bool,
    mask: AssignmentMask,
    repairs: Repairs,
    error: Option<PyErr>,
}

impl CallablePolicy<'_> {
    fn try_act(&mut self, observation: &[f64], action: &mut JointAction) -> PyResult<()> {
        let py = self.act.py();
        let obs = PyArray1::from_slice(py, observation);
        let out = self.act.call1((obs,))?;
        type Out<'a> = (
            PyReadonlyArray2<'a, i64>,
            PyReadonlyArray2<'a, f64>,
            PyReadonlyArray1<'a, f64>,
            PyReadonlyArray1<'a, f64>,
            PyReadonlyArray1<'a, f64>,
        );
        let (assignment, power_w, speed, azimuth, polar): Out<'_> = out.extract().map_err(|e| {
            PyTypeError::new_err(format!(
                "the policy must return (assignment int64 [M, N], power_w [M, N], speed_mps, \
                 azimuth_rad, polar_rad [M]) as float64 arrays: {e}"
            ))
        })?;
        let mut r = Repairs::default();
        fill_checked_action(
            self.dims,
            &assignment,
            &power_w,
            &speed,
            &azimuth,
            &polar,
            action,
            self.repair.then_some((&mut self.mask, &mut r)),
        )?;
        self.repairs.add(r);
        Ok(())
    }
}

impl Policy for CallablePolicy<'_> {
    fn name(&self) -> &str {
        "python"
    }

    fn reset(&mut self, seed: u64) {
        if let (None, Some(reset)) = (&self.error, &self.reset) {
            if let Err(e) = reset.call1((seed,)) {
                self.error = Some(e);
            }
        }
    }

    fn act(&mut self, observation: &[f64], action: &mut JointAction) {
        if self.error.is_none() {
            match self.try_act(observation, action) {
                Ok(()) => return,
                Err(e) => self.error = Some(e),
            }
        }
        // An action the environment refuses, so the evaluation stops at this slot.
        action.uavs.iter_mut().for_each(|u| u.speed_mps = f64::NAN);
    }
}

/// [`evaluate`] of a Python policy: `act(observation) -> (assignment, power_w, speed_mps,
/// azimuth_rad, polar_rad)` arrays, `reset(seed)` or None, on the same episodes as `eval` and
/// `evaluate(NAME)` for the same `seed`. With `repair`, invalid actions are repaired as the
/// env's `invalid_actions="repair"` does (their counts under "repairs"), otherwise refused.
#[pyfunction]
#[pyo3(signature = (act, reset, episodes, seed, repair, config=None, **overrides))]
#[allow(clippy::too_many_arguments)]
fn evaluate_callable<'py>(
    py: Python<'py>,
    act: Bound<'py, PyAny>,
    reset: Option<Bound<'py, PyAny>>,
    episodes: usize,
    seed: u64,
    repair: bool,
    config: Option<&Bound<'py, PyAny>>,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    if !act.is_callable() {
        return Err(PyTypeError::new_err("the policy must be callable"));
    }
    let c = config_of(config, overrides)?;
    let mut p = CallablePolicy {
        act,
        reset,
        dims: Dims::of(&c),
        repair,
        mask: AssignmentMask::new(c.num_users),
        repairs: Repairs::default(),
        error: None,
    };
    // The GIL is held throughout: every slot calls back into Python.
    let result = swarm_env::evaluate(&mut p, &c, episodes, seed);
    if let Some(e) = p.error.take() {
        return Err(e);
    }
    let e = result.map_err(|e| value_error(e.to_string()))?;
    let out = evaluation_dict(py, &e)?;
    out.set_item("repairs", p.repairs.to_dict(py)?)?;
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// The model's formulas, for checking against reference values (SPEC §3–5).

/// P_LoS of a UAV at height `h_m` and horizontal distance `d2d_m` (SPEC §3).
#[pyfunction]
fn los_probability(d2d_m: f64, h_m: f64) -> f64 {
    channel::los_probability(d2d_m, h_m)
}

/// (LoS, NLoS) path loss (dB) of the UMi-AV model (SPEC §3).
#[pyfunction]
fn path_losses_db(d2d_m: f64, h_m: f64, fc_ghz: f64) -> (f64, f64) {
    let l = channel::path_losses(d2d_m, h_m, fc_ghz);
    (l.los_db, l.nlos_db)
}

/// The mean path loss (dB), LoS/NLoS weighted, plus `obstruction_extra_db` if obstructed.
#[pyfunction]
fn mean_path_loss_db(
    d2d_m: f64,
    h_m: f64,
    fc_ghz: f64,
    obstructed: bool,
    obstruction_extra_db: f64,
) -> f64 {
    channel::mean_path_loss_db(d2d_m, h_m, fc_ghz, obstructed, obstruction_extra_db)
}

/// Rates of every GU (bit/s/Hz, eq. 7) and their sum (eq. 8) for `assignment` int64 [M, N]
/// (-1 or K idle), `power_w` [M, N], channel power `gains` [M, K] and the noise in dBm.
#[pyfunction]
fn user_rates<'py>(
    py: Python<'py>,
    assignment: PyReadonlyArray2<'py, i64>,
    power_w: PyReadonlyArray2<'py, f64>,
    gains: PyReadonlyArray2<'py, f64>,
    noise_dbm: f64,
) -> PyResult<(Bound<'py, PyArray1<f64>>, f64)> {
    let (m, n) = (assignment.shape()[0], assignment.shape()[1]);
    if m == 0 || n == 0 {
        return Err(value_error(format!(
            "`assignment` has shape {:?}: at least one UAV and one subcarrier",
            assignment.shape()
        )));
    }
    check_shape("power_w", power_w.shape(), &[m, n])?;
    if gains.shape()[0] != m {
        return Err(value_error(format!(
            "`gains` has shape {:?}, expected [{m}, K]",
            gains.shape()
        )));
    }
    let k = gains.shape()[1];
    let mut choices = Vec::with_capacity(m * n);
    for (i, &a) in assignment.as_array().iter().enumerate() {
        choices.push(decode_choice(a, k).ok_or_else(|| {
            value_error(format!(
                "assignment[{}][{}] = {a} is not a GU or idle",
                i / n,
                i % n
            ))
        })?);
    }
    let mut taken = AssignmentMask::new(k);
    for (i, &c) in choices.iter().enumerate() {
        taken
            .choose(c)
            .map_err(|e| value_error(format!("assignment[{}][{}]: {e}", i / n, i % n)))?;
    }
    let power: Vec<f64> = power_w.as_array().iter().copied().collect();
    let gains: Vec<f64> = gains.as_array().iter().copied().collect();
    let allocation = Allocation {
        assignment: &choices,
        power_w: &power,
        num_subcarriers: n,
    };
    let mut rates = vec![0.0; k];
    let sum = rates_of(
        &allocation,
        &gains,
        channel::dbm_to_w(noise_dbm),
        &mut rates,
    );
    Ok((PyArray1::from_vec(py, rates), sum))
}

/// Jain's fairness index of `values` (eq. 9).
#[pyfunction]
fn jain_index(values: Vec<f64>) -> PyResult<f64> {
    if values.is_empty() {
        return Err(value_error("jain_index of no values"));
    }
    Ok(swarm_env::fairness::jain_index(&values))
}

/// Propulsion energy of one UAV in one slot (eq. 14–15, J) with the paper's airframe, from its
/// velocity and the previous slot's (m/s), under `acceleration_energy` ("full" or "tangential").
#[pyfunction]
#[pyo3(signature = (velocity_mps, prev_velocity_mps, slot_s=1.0, acceleration_energy="full", descent_recovers_energy=false))]
fn propulsion_energy_j(
    velocity_mps: [f64; 3],
    prev_velocity_mps: [f64; 3],
    slot_s: f64,
    acceleration_energy: &str,
    descent_recovers_energy: bool,
) -> PyResult<f64> {
    let acceleration = match acceleration_energy {
        "full" => AccelerationEnergy::Full,
        "tangential" => AccelerationEnergy::Tangential,
        other => {
            return Err(value_error(format!(
                "acceleration_energy {other:?}: \"full\" or \"tangential\""
            )))
        }
    };
    let v = |a: [f64; 3]| nalgebra::Vector3::new(a[0], a[1], a[2]);
    Ok(energy_j(
        &v(velocity_mps),
        &v(prev_velocity_mps),
        slot_s,
        &Airframe::default(),
        swarm_env::EnergyReading {
            acceleration,
            descent_recovers_energy,
        },
    ))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_class::<PyPolicy>()?;
    m.add_function(wrap_pyfunction!(resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_callable, m)?)?;
    m.add_function(wrap_pyfunction!(los_probability, m)?)?;
    m.add_function(wrap_pyfunction!(path_losses_db, m)?)?;
    m.add_function(wrap_pyfunction!(mean_path_loss_db, m)?)?;
    m.add_function(wrap_pyfunction!(user_rates, m)?)?;
    m.add_function(wrap_pyfunction!(jain_index, m)?)?;
    m.add_function(wrap_pyfunction!(propulsion_energy_j, m)?)?;
    Ok(())
}
