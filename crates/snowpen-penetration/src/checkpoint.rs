//! Checkpoints of a penetration run: the DEM state and the counters of the [`Push`] and of the
//! file observers, written so that a kill at any moment leaves a consistent pair, and the
//! schedule that takes them on a wall-clock interval or a step interval, or stops the run after
//! a number of steps (`run.checkpoint_interval_s`, `run.checkpoint_interval_steps`,
//! `run.stop_after_steps`).

use crate::push::{Pause, Push, PushProgress};
use crate::{io, SceneError, ValidSceneParams, SCENE_VERSION};
use serde::{Deserialize, Serialize};
use snowpen_core::Packing;
use snowpen_dem::State;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a checkpoint records besides the DEM state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct CheckpointProgress {
    pub scene_version: u32,
    pub key: String,
    /// File (in the checkpoint directory) holding the DEM state this progress belongs to.
    #[serde(default)]
    pub state_file: String,
    /// The push driver's counters.
    #[serde(flatten)]
    pub push: PushProgress,
    /// Records in the force log.
    pub records: u64,
    /// Index of the next snapshot.
    pub next_snapshot: u32,
    /// Snapshot files written: (time [s], part, file name).
    pub pvd: Vec<(f64, u32, String)>,
}

/// The key a checkpoint must match to be resumed: the scene version, the packing and the
/// parameters that shape the result ([`crate::SceneParams::key_value`]).
pub(crate) fn run_key(packing: &Packing, params: &ValidSceneParams) -> Result<String, SceneError> {
    let text = serde_json::to_string(&(SCENE_VERSION, params.get().key_value(), packing))
        .map_err(|e| SceneError::Resume(e.to_string()))?;
    Ok(blake3::hash(text.as_bytes()).to_hex().to_string())
}

/// Writes a checkpoint so that a kill at any moment leaves a consistent (state, progress) pair:
/// the state goes to a step-numbered file first, then `progress.json` (which names that file) is
/// replaced atomically, and only then are older state files removed.
pub(crate) fn save_checkpoint(
    dir: &Path,
    state: &State,
    prog: &CheckpointProgress,
) -> Result<(), SceneError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let state_file = format!("state-{:012}.json", state.step_count);
    state.save_checkpoint(&dir.join(&state_file))?;
    let mut prog = prog.clone();
    prog.state_file = state_file.clone();
    let tmp = dir.join("progress.json.tmp");
    let text = serde_json::to_string(&prog).map_err(|e| SceneError::Resume(e.to_string()))?;
    {
        // Written in two halves with the test hold point between them (`snowpen_core::hold`):
        // a kill there leaves a new state file and a half-written `progress.json.tmp`.
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
        let (a, b) = text.as_bytes().split_at(text.len() / 2);
        f.write_all(a).map_err(|e| io(&tmp, e))?;
        if snowpen_core::hold::matches(
            "checkpoint-write",
            prog.push.settle_steps + prog.push.push_steps,
        ) {
            f.sync_all().map_err(|e| io(&tmp, e))?;
            snowpen_core::hold::point(
                "checkpoint-write",
                prog.push.settle_steps + prog.push.push_steps,
            );
        }
        f.write_all(b).map_err(|e| io(&tmp, e))?;
    }
    let dst = dir.join("progress.json");
    std::fs::rename(&tmp, &dst).map_err(|e| io(&dst, e))?;
    // Older states are no longer referenced; removing them is best-effort.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("state") && name.ends_with(".json") && name != state_file {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// The checkpoint in `dir` if it belongs to `key` and this scene version.
pub(crate) fn load_checkpoint(dir: &Path, key: &str) -> Option<(State, CheckpointProgress)> {
    let text = std::fs::read_to_string(dir.join("progress.json")).ok()?;
    let prog: CheckpointProgress = serde_json::from_str(&text).ok()?;
    if prog.key != key || prog.scene_version != SCENE_VERSION || prog.state_file.is_empty() {
        return None;
    }
    let state = State::load_checkpoint(&dir.join(&prog.state_file)).ok()?;
    Some((state, prog))
}

/// Takes checkpoints every `interval_s` of wall-clock time and every `interval_steps` steps of
/// this call (0 = never, each) and stops the run after `stop_after_steps` steps of this call.
pub(crate) struct Checkpointer {
    pub dir: PathBuf,
    pub key: String,
    pub interval_s: f64,
    pub interval_steps: u64,
    pub stop_after_steps: Option<u64>,
    pub last: Instant,
}

impl Checkpointer {
    /// Saves `push` with the file observers' counters.
    pub fn save(
        &mut self,
        push: &Push,
        records: u64,
        next_snapshot: u32,
        pvd: &[(f64, u32, String)],
    ) -> Result<(), SceneError> {
        let prog = CheckpointProgress {
            scene_version: SCENE_VERSION,
            key: self.key.clone(),
            state_file: String::new(),
            push: push.progress.clone(),
            records,
            next_snapshot,
            pvd: pvd.to_vec(),
        };
        save_checkpoint(&self.dir, &push.state, &prog)?;
        self.last = Instant::now();
        Ok(())
    }

    /// What is due before the next step, `steps_this_call` steps into this call.
    pub fn due(&self, steps_this_call: u64) -> Pause {
        if self.stop_after_steps.is_some_and(|n| steps_this_call >= n) {
            Pause::Stop
        } else if (self.interval_steps > 0
            && steps_this_call > 0
            && steps_this_call.is_multiple_of(self.interval_steps))
            || (self.interval_s > 0.0 && self.last.elapsed().as_secs_f64() >= self.interval_s)
        {
            Pause::Checkpoint
        } else {
            Pause::No
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn progress(push_steps: u64) -> CheckpointProgress {
        CheckpointProgress {
            scene_version: SCENE_VERSION,
            key: "k".into(),
            state_file: String::new(),
            push: PushProgress {
                settle_done: true,
                settle_steps: 0,
                push_steps,
                initial_clump_m: Vec::new(),
                initial_spheres: Vec::new(),
                surface_z_m: 0.0,
                sample_top_z_m: 0.0,
                push_start_time_s: 0.0,
                critical_time_step_s: 1e-8,
                time_step_limit: None,
                critical_time_step_every_candidate_s: 0.0,
                settle_step_total: None,
                first_contact_depth_m: None,
                wall_time_s: 0.0,
                cpu_time_s: Some(0.0),
            },
            records: push_steps,
            next_snapshot: 0,
            pvd: Vec::new(),
        }
    }

    /// Regression: a kill between writing the new state and replacing `progress.json` used to
    /// pair the old progress with the new state (both had fixed names).
    #[test]
    fn kill_between_state_and_progress_resumes_a_consistent_pair() {
        let dir = tempfile::tempdir().unwrap();
        let state = State {
            step_count: 100,
            ..State::default()
        };
        save_checkpoint(dir.path(), &state, &progress(100)).unwrap();
        // Simulate the next checkpoint dying after its state file was written.
        let later = State {
            step_count: 200,
            ..State::default()
        };
        later
            .save_checkpoint(&dir.path().join("state-000000000200.json"))
            .unwrap();
        let (loaded, prog) = load_checkpoint(dir.path(), "k").unwrap();
        assert_eq!(prog.push.push_steps, 100);
        assert_eq!(loaded.step_count, 100);
        // A completed checkpoint replaces the pair and removes unreferenced states.
        save_checkpoint(dir.path(), &later, &progress(200)).unwrap();
        let (loaded, prog) = load_checkpoint(dir.path(), "k").unwrap();
        assert_eq!((loaded.step_count, prog.push.push_steps), (200, 200));
        let states: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("state"))
            .collect();
        assert_eq!(states.len(), 1);
        // A different key is not resumed.
        assert!(load_checkpoint(dir.path(), "other").is_none());
    }
}
