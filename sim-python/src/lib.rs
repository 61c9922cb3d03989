//! `omnidrive_sim`: the OmniRobot simulator of `omnidrive-sim`, unchanged, for Python.
//!
//! Two classes, both stepping [`ImageEnv`] (the same rendering, randomisation and reward
//! code as `omnidrive sim dataset` and `omnidrive eval`):
//!
//! * `Env`: one episode at a time; `reset(seed)` and `step(action)` return fresh numpy
//!   arrays.
//! * `VecEnv`: N environments stepped in one call with the GIL released, writing into
//!   arrays the caller allocated once (no per-env Python work, no allocation per step);
//!   an environment whose episode ends is reset in the same call (gymnasium's same-step
//!   autoreset) with the next seed of its own deterministic sequence.
//!
//! The gymnasium wrappers (`omnidrive.sim.OmniRobotEnv`, `omnidrive/OmniRobot-v0`) live in
//! `host/python/omnidrive/sim/`.
use std::path::Path;

use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadwriteArray1, PyReadwriteArray2, PyReadwriteArray4};
use omnidrive_sim::eval::episode_seed;
use omnidrive_sim::ground_truth::{STATE_FIELDS, STATE_LAYOUT, STATE_LEN};
use omnidrive_sim::image_env::{ImageEnv, ImageEnvConfig};
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::{Action, EnvConfig, Look, RenderConfig, SimError, StepResult, Task};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

create_exception!(
    omnidrive_sim,
    SimulatorError,
    PyValueError,
    "A simulator configuration or call that cannot be honoured; the message says what was wrong and what to do."
);

fn sim_err(e: SimError) -> PyErr {
    SimulatorError::new_err(e.to_string())
}

/// The look and the configuration both classes are built from (the look's assets are
/// read and decoded once, however many environments share them).
fn setup(task: &str, size: u32, assets: Option<&str>, randomize: bool, short_episodes: bool, max_steps: u32) -> PyResult<(Look, ImageEnvConfig)> {
    let task: Task = task.parse().map_err(sim_err)?;
    let look = match assets {
        Some(dir) => Look::from_dir(Path::new(dir)).map_err(sim_err)?,
        None => Look::procedural(),
    };
    let cfg = ImageEnvConfig {
        env: EnvConfig { short_episodes, max_steps, ..EnvConfig::new(task) },
        render: RenderConfig::new(size, size),
        randomization: randomize.then_some(Randomization::STANDARD),
    };
    Ok((look, cfg))
}

fn image_env(look: &Look, cfg: ImageEnvConfig) -> PyResult<ImageEnv> {
    ImageEnv::new(look, cfg, 0).map_err(sim_err)
}

fn action(a: i64) -> PyResult<Action> {
    Action::from_index(a).map_err(sim_err)
}

/// `(terminated, truncated)` in gymnasium's sense: running out of steps is a truncation,
/// a task's own end (short episodes) a termination.
fn ends(r: &StepResult, env: &ImageEnv) -> (bool, bool) {
    let steps = env.env().steps();
    let truncated = r.done && steps >= env.config().env.max_steps;
    (r.done && !truncated, truncated)
}

fn state_f32(env: &ImageEnv) -> [f32; STATE_LEN] {
    env.state().0
}

/// One simulated OmniRobot episode with camera images.
///
/// Env(task="TR", size=64, assets=None, randomize=False, short_episodes=False, max_steps=251)
///
/// task: TR, TC, TE or TE-late. size: image side in px (8..=1024). assets: a folder with
/// robotics-rl-srl's arena images (the original look); None renders the procedural look.
/// randomize: the bundled student's training randomisation (Randomization::STANDARD).
/// A new Env is in the episode of seed 0 until the first reset().
#[pyclass(module = "omnidrive_sim", name = "Env")]
struct PyEnv {
    inner: ImageEnv,
    look: String,
}

impl PyEnv {
    fn obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let f = self.inner.frame();
        PyArray1::from_slice(py, &f.data).reshape([f.height as usize, f.width as usize, 3])
    }
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (task = "TR", size = 64, assets = None, randomize = false, short_episodes = false, max_steps = 251))]
    fn new(task: &str, size: u32, assets: Option<&str>, randomize: bool, short_episodes: bool, max_steps: u32) -> PyResult<Self> {
        let (look, cfg) = setup(task, size, assets, randomize, short_episodes, max_steps)?;
        Ok(PyEnv { inner: image_env(&look, cfg)?, look: look.name })
    }

    /// Starts the episode of `seed`; returns (image uint8 HxWx3, state float32[6] in
    /// layout STATE_LAYOUT).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<(Bound<'py, PyArray3<u8>>, Bound<'py, PyArray1<f32>>)> {
        self.inner.reset(seed).map_err(sim_err)?;
        Ok((self.obs(py)?, PyArray1::from_slice(py, &state_f32(&self.inner))))
    }

    /// One action (0=+x, 1=-x, 2=+y, 3=-y); returns
    /// (image, state, reward, terminated, truncated, bumped).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action_index: i64,
    ) -> PyResult<(Bound<'py, PyArray3<u8>>, Bound<'py, PyArray1<f32>>, f64, bool, bool, bool)> {
        let r = self.inner.step(action(action_index)?).map_err(sim_err)?;
        let (terminated, truncated) = ends(&r, &self.inner);
        Ok((self.obs(py)?, PyArray1::from_slice(py, &state_f32(&self.inner)), r.reward, terminated, truncated, r.bumped))
    }

    /// The current image (uint8 HxWx3).
    fn frame<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        self.obs(py)
    }

    /// Task name (TR, TC, TE, TE-late).
    #[getter]
    fn task(&self) -> &'static str {
        self.inner.config().env.task.name()
    }
    /// Image side (px).
    #[getter]
    fn size(&self) -> u32 {
        self.inner.config().render.width
    }
    /// Look rendered: "procedural" or the assets folder's.
    #[getter]
    fn look(&self) -> &str {
        &self.look
    }
    /// Episode length limit (steps).
    #[getter]
    fn max_steps(&self) -> u32 {
        self.inner.config().env.max_steps
    }
    /// Steps taken in this episode.
    #[getter]
    fn steps(&self) -> u32 {
        self.inner.env().steps()
    }
}

/// N OmniRobot environments stepped together in Rust.
///
/// VecEnv(num_envs, task="TR", size=64, assets=None, randomize=False, short_episodes=False,
/// max_steps=251). Episode k of environment i runs with seed episode_seed(seed, i + k*N)
/// (SplitMix64, as `omnidrive eval`), where `seed` is the one given to reset().
#[pyclass(module = "omnidrive_sim", name = "VecEnv")]
struct PyVecEnv {
    envs: Vec<ImageEnv>,
    /// Episodes started so far by each environment.
    episodes: Vec<u64>,
    base_seed: u64,
    look: String,
}

/// Output buffers of one batched call, each with N rows.
struct Outputs<'a> {
    obs: &'a mut [u8],
    states: &'a mut [f32],
}

impl PyVecEnv {
    fn frame_len(&self) -> usize {
        let c = self.envs[0].config().render;
        c.width as usize * c.height as usize * 3
    }

    fn check_rows(&self, what: &str, got: usize, per_env: usize) -> PyResult<()> {
        let want = self.envs.len() * per_env;
        if got != want {
            return Err(SimulatorError::new_err(format!(
                "{what} holds {got} values, expected {want} ({} envs x {per_env}): allocate it with the shape the env's spaces give",
                self.envs.len()
            )));
        }
        Ok(())
    }

    fn write_row(env: &ImageEnv, i: usize, out: &mut Outputs<'_>, frame_len: usize) {
        out.obs[i * frame_len..(i + 1) * frame_len].copy_from_slice(&env.frame().data);
        out.states[i * STATE_LEN..(i + 1) * STATE_LEN].copy_from_slice(&state_f32(env));
    }

    fn reset_env(&mut self, i: usize) -> Result<(), SimError> {
        let n = self.envs.len() as u64;
        let index = i as u64 + self.episodes[i] * n;
        self.episodes[i] += 1;
        self.envs[i].reset(episode_seed(self.base_seed, index as usize)).map(|_| ())
    }
}

#[pymethods]
impl PyVecEnv {
    #[new]
    #[pyo3(signature = (num_envs, task = "TR", size = 64, assets = None, randomize = false, short_episodes = false, max_steps = 251))]
    fn new(num_envs: usize, task: &str, size: u32, assets: Option<&str>, randomize: bool, short_episodes: bool, max_steps: u32) -> PyResult<Self> {
        if !(1..=4096).contains(&num_envs) {
            return Err(SimulatorError::new_err(format!("num_envs = {num_envs}: use 1..=4096 environments")));
        }
        let (look, cfg) = setup(task, size, assets, randomize, short_episodes, max_steps)?;
        let envs = (0..num_envs).map(|_| image_env(&look, cfg)).collect::<PyResult<Vec<_>>>()?;
        Ok(PyVecEnv { episodes: vec![0; num_envs], envs, base_seed: 0, look: look.name })
    }

    /// Starts every environment's first episode of the sequence of `seed`, writing the
    /// images into `obs` (uint8, N*H*W*3 values, C order) and the states into `states`
    /// (float32, N*STATE_LEN).
    fn reset_into(&mut self, py: Python<'_>, seed: u64, mut obs: PyReadwriteArray4<'_, u8>, mut states: PyReadwriteArray2<'_, f32>) -> PyResult<()> {
        let frame_len = self.frame_len();
        let obs = obs.as_slice_mut().map_err(|e| SimulatorError::new_err(format!("obs: {e}: pass a C-contiguous array")))?;
        let states = states.as_slice_mut().map_err(|e| SimulatorError::new_err(format!("states: {e}: pass a C-contiguous array")))?;
        self.check_rows("obs", obs.len(), frame_len)?;
        self.check_rows("states", states.len(), STATE_LEN)?;
        py.detach(|| {
            self.base_seed = seed;
            self.episodes.iter_mut().for_each(|e| *e = 0);
            let mut out = Outputs { obs, states };
            for i in 0..self.envs.len() {
                self.reset_env(i)?;
                Self::write_row(&self.envs[i], i, &mut out, frame_len);
            }
            Ok::<(), SimError>(())
        })
        .map_err(sim_err)
    }

    /// Steps environment i with actions[i] (int64, 0..4) and writes its new image, state,
    /// reward, terminated and truncated flags (uint8 0/1) into row i of the arrays. Where an
    /// episode ended, its last image and state go to row i of `final_obs` / `final_states`
    /// and row i of `obs` / `states` holds the first of the next episode (same-step
    /// autoreset); rows of environments that did not end are left as they were there.
    #[allow(clippy::too_many_arguments)]
    fn step_into(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray1<'_, i64>,
        mut obs: PyReadwriteArray4<'_, u8>,
        mut states: PyReadwriteArray2<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f64>,
        mut terminated: PyReadwriteArray1<'_, u8>,
        mut truncated: PyReadwriteArray1<'_, u8>,
        mut final_obs: PyReadwriteArray4<'_, u8>,
        mut final_states: PyReadwriteArray2<'_, f32>,
    ) -> PyResult<()> {
        let contiguous = |what: &str, e: numpy::AsSliceError| SimulatorError::new_err(format!("{what}: {e}: pass a C-contiguous array"));
        let frame_len = self.frame_len();
        let actions = actions.as_slice().map_err(|e| contiguous("actions", e))?;
        let obs = obs.as_slice_mut().map_err(|e| contiguous("obs", e))?;
        let states = states.as_slice_mut().map_err(|e| contiguous("states", e))?;
        let rewards = rewards.as_slice_mut().map_err(|e| contiguous("rewards", e))?;
        let terminated = terminated.as_slice_mut().map_err(|e| contiguous("terminated", e))?;
        let truncated = truncated.as_slice_mut().map_err(|e| contiguous("truncated", e))?;
        let final_obs = final_obs.as_slice_mut().map_err(|e| contiguous("final_obs", e))?;
        let final_states = final_states.as_slice_mut().map_err(|e| contiguous("final_states", e))?;
        for (what, len, per) in [
            ("actions", actions.len(), 1),
            ("obs", obs.len(), frame_len),
            ("states", states.len(), STATE_LEN),
            ("rewards", rewards.len(), 1),
            ("terminated", terminated.len(), 1),
            ("truncated", truncated.len(), 1),
            ("final_obs", final_obs.len(), frame_len),
            ("final_states", final_states.len(), STATE_LEN),
        ] {
            self.check_rows(what, len, per)?;
        }
        // every action checked before any environment moves: a bad one steps none of them
        if let Some(&bad) = actions.iter().find(|&&a| Action::from_index(a).is_err()) {
            return Err(sim_err(SimError::BadAction(bad)));
        }
        if self.episodes.contains(&0) {
            return Err(SimulatorError::new_err("step_into before reset_into: reset the environments first"));
        }
        py.detach(|| {
            let mut out = Outputs { obs, states };
            let mut last = Outputs { obs: final_obs, states: final_states };
            for (i, &a) in actions.iter().enumerate() {
                let r = self.envs[i].step(Action::from_index(a)?)?;
                let (term, trunc) = ends(&r, &self.envs[i]);
                rewards[i] = r.reward;
                terminated[i] = u8::from(term);
                truncated[i] = u8::from(trunc);
                if r.done {
                    Self::write_row(&self.envs[i], i, &mut last, frame_len);
                    self.reset_env(i)?;
                }
                Self::write_row(&self.envs[i], i, &mut out, frame_len);
            }
            Ok::<(), SimError>(())
        })
        .map_err(sim_err)
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
    /// Task name.
    #[getter]
    fn task(&self) -> &'static str {
        self.envs[0].config().env.task.name()
    }
    /// Image side (px).
    #[getter]
    fn size(&self) -> u32 {
        self.envs[0].config().render.width
    }
    /// Look rendered.
    #[getter]
    fn look(&self) -> &str {
        &self.look
    }
    /// The seed environment i's current episode started from.
    fn episode_seed_of(&self, i: usize) -> PyResult<u64> {
        let n = self.envs.len();
        match self.episodes.get(i) {
            Some(&k) if k > 0 => Ok(episode_seed(self.base_seed, i + (k as usize - 1) * n)),
            Some(_) => Err(SimulatorError::new_err("no episode started yet: call reset_into first")),
            None => Err(SimulatorError::new_err(format!("env {i} does not exist: there are {n}"))),
        }
    }
}

/// Seed of episode `index` of a sequence with base `seed` (what `omnidrive eval` uses).
#[pyfunction(name = "episode_seed")]
fn py_episode_seed(seed: u64, index: usize) -> u64 {
    episode_seed(seed, index)
}

#[pymodule(name = "omnidrive_sim")]
fn omnidrive_sim_python(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_class::<PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(py_episode_seed, m)?)?;
    m.add("SimulatorError", m.py().get_type::<SimulatorError>())?;
    m.add("STATE_LEN", STATE_LEN)?;
    m.add("STATE_LAYOUT", STATE_LAYOUT)?;
    m.add("STATE_FIELDS", STATE_FIELDS)?;
    m.add("ACTIONS", ["+x", "-x", "+y", "-y"])?;
    Ok(())
}
