//! ViNT as a local policy: a user-supplied ONNX export with inputs `obs_img`
//! f32 [B, 18, 64, 85] (five past frames and the current one stacked on channels,
//! oldest first, ImageNet-normalised) and `goal_img` f32 [B, 3, 64, 85] (the goal
//! crop), and outputs distance [B, 1] and waypoints [B, 5, 4] (cumulative x forward,
//! y left, then cos/sin of the heading). Outputs are bound by position because their
//! names vary between exports; inputs by name when the export uses the usual ones.
//! The first waypoint is mapped to a discrete action.

use super::{LocalPolicy, PolicyInput};
use crate::error::LocalNavError;
use navi_domain::{Action, RgbImage};
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Size};
use opencv::imgproc;
use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Mutex};

pub const VINT_WIDTH: usize = 85;
pub const VINT_HEIGHT: usize = 64;
/// Frames in the observation context: five past ones and the current one.
pub const VINT_CONTEXT: usize = 6;
const PLANE: usize = VINT_WIDTH * VINT_HEIGHT;
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Largest model file accepted, bytes.
pub const MAX_MODEL_BYTES: u64 = 512 * 1024 * 1024;

/// A loaded ViNT export, shared by every segment that uses it.
pub struct VintModel {
    session: Mutex<ort::session::Session>,
    obs_input: String,
    goal_input: String,
}

impl std::fmt::Debug for VintModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VintModel")
            .field("obs_input", &self.obs_input)
            .field("goal_input", &self.goal_input)
            .finish_non_exhaustive()
    }
}

/// The model's answer for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VintOutput {
    pub distance: f32,
    pub waypoints: [[f32; 4]; 5],
}

impl VintModel {
    pub fn from_bytes(model: &[u8], threads: usize) -> Result<Self, LocalNavError> {
        let session = navi_vision::onnx::session_from_memory(model, threads)?;
        let inputs: Vec<String> = session
            .inputs()
            .iter()
            .map(|i| i.name().to_string())
            .collect();
        if inputs.len() != 2 {
            return Err(LocalNavError::Model(format!(
                "expected 2 inputs (obs_img, goal_img), the model has {inputs:?}"
            )));
        }
        if session.outputs().len() < 2 {
            return Err(LocalNavError::Model(format!(
                "expected 2 outputs (distance, waypoints), the model has {}",
                session.outputs().len()
            )));
        }
        let pick = |name: &str, fallback: usize| {
            inputs
                .iter()
                .find(|n| n.as_str() == name)
                .cloned()
                .unwrap_or_else(|| inputs[fallback].clone())
        };
        let (obs_input, goal_input) = (pick("obs_img", 0), pick("goal_img", 1));
        if obs_input == goal_input {
            return Err(LocalNavError::Model(format!(
                "cannot tell the observation input from the goal input in {inputs:?}"
            )));
        }
        Ok(VintModel {
            session: Mutex::new(session),
            obs_input,
            goal_input,
        })
    }

    pub fn from_file(path: &Path, threads: usize) -> Result<Self, LocalNavError> {
        let size = std::fs::metadata(path)?.len();
        if size > MAX_MODEL_BYTES {
            return Err(LocalNavError::Model(format!(
                "{} is {size} bytes, more than the {MAX_MODEL_BYTES} byte limit",
                path.display()
            )));
        }
        Self::from_bytes(&std::fs::read(path)?, threads)
    }

    /// Runs one step. `obs` is [18, 64, 85], `goal` [3, 64, 85], both normalised.
    pub fn infer(&self, obs: Vec<f32>, goal: Vec<f32>) -> Result<VintOutput, LocalNavError> {
        let obs = ort::value::Tensor::from_array((
            [1usize, 3 * VINT_CONTEXT, VINT_HEIGHT, VINT_WIDTH],
            obs,
        ))?;
        let goal = ort::value::Tensor::from_array(([1usize, 3, VINT_HEIGHT, VINT_WIDTH], goal))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| LocalNavError::Model("model lock poisoned".into()))?;
        let outputs = session.run(ort::inputs![
            self.obs_input.as_str() => obs,
            self.goal_input.as_str() => goal,
        ])?;
        let (_, distance) = outputs[0].try_extract_tensor::<f32>()?;
        let (_, wp) = outputs[1].try_extract_tensor::<f32>()?;
        if distance.is_empty() || wp.len() < 20 {
            return Err(LocalNavError::Model(format!(
                "outputs have {} and {} values, expected 1 and 20",
                distance.len(),
                wp.len()
            )));
        }
        let mut waypoints = [[0.0f32; 4]; 5];
        for (k, w) in waypoints.iter_mut().enumerate() {
            w.copy_from_slice(&wp[k * 4..k * 4 + 4]);
        }
        Ok(VintOutput {
            distance: distance[0],
            waypoints,
        })
    }
}

/// Resizes `img` to 85x64 and writes it as normalised CHW floats.
pub fn preprocess(img: &RgbImage) -> Result<Vec<f32>, LocalNavError> {
    let flat = Mat::from_slice(&img.data)?;
    let rgb = flat.reshape(3, img.height as i32)?;
    let mut small = Mat::default();
    imgproc::resize(
        &rgb,
        &mut small,
        Size::new(VINT_WIDTH as i32, VINT_HEIGHT as i32),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )?;
    let small = if small.is_continuous() {
        small
    } else {
        small.try_clone()?
    };
    let bytes = small.data_bytes()?;
    let mut out = vec![0.0f32; 3 * PLANE];
    for (i, px) in bytes.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * PLANE + i] = (px[c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    Ok(out)
}

/// Maps a waypoint (x forward, y left, metres) to an action: forward when its
/// bearing is within `tolerance_deg`, otherwise a turn toward it.
pub fn waypoint_action(x: f32, y: f32, tolerance_deg: f64) -> Action {
    if !(x.is_finite() && y.is_finite()) || (x.abs() < 1e-6 && y.abs() < 1e-6) {
        return Action::MoveForward;
    }
    let bearing_left_deg = (y as f64).atan2(x as f64).to_degrees();
    if bearing_left_deg.abs() <= tolerance_deg {
        Action::MoveForward
    } else if bearing_left_deg > 0.0 {
        Action::TurnLeft
    } else {
        Action::TurnRight
    }
}

/// One segment's ViNT policy: the frame context and the goal.
pub struct VintPolicy {
    model: Arc<VintModel>,
    goal: Vec<f32>,
    context: VecDeque<Vec<f32>>,
    tolerance_deg: f64,
    last: Option<VintOutput>,
}

impl VintPolicy {
    pub fn new(
        model: Arc<VintModel>,
        goal_crop: &RgbImage,
        tolerance_deg: f64,
    ) -> Result<Self, LocalNavError> {
        Ok(VintPolicy {
            model,
            goal: preprocess(goal_crop)?,
            context: VecDeque::with_capacity(VINT_CONTEXT),
            tolerance_deg,
            last: None,
        })
    }

    /// The model's last answer.
    pub fn last_output(&self) -> Option<VintOutput> {
        self.last
    }

    fn observation(&self) -> Vec<f32> {
        // Pad with the oldest frame until six frames have been seen.
        let mut obs = Vec::with_capacity(3 * VINT_CONTEXT * PLANE);
        let missing = VINT_CONTEXT - self.context.len();
        if let Some(first) = self.context.front() {
            for _ in 0..missing {
                obs.extend_from_slice(first);
            }
        }
        for f in &self.context {
            obs.extend_from_slice(f);
        }
        obs
    }
}

impl LocalPolicy for VintPolicy {
    fn name(&self) -> &'static str {
        "vint"
    }

    fn act(&mut self, input: &PolicyInput<'_>) -> Result<Action, LocalNavError> {
        if self.context.len() == VINT_CONTEXT {
            self.context.pop_front();
        }
        self.context.push_back(preprocess(input.rgb)?);
        let out = self.model.infer(self.observation(), self.goal.clone())?;
        self.last = Some(out);
        let [x, y, _, _] = out.waypoints[0];
        Ok(waypoint_action(x, y, self.tolerance_deg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_map_to_actions() {
        let table = [
            ((1.0, 0.0), Action::MoveForward),
            ((1.0, 0.05), Action::MoveForward),
            ((1.0, 0.5), Action::TurnLeft),
            ((1.0, -0.5), Action::TurnRight),
            ((-1.0, 0.1), Action::TurnLeft),
            ((0.0, -1.0), Action::TurnRight),
            ((0.0, 0.0), Action::MoveForward),
            ((f32::NAN, 1.0), Action::MoveForward),
        ];
        for ((x, y), expected) in table {
            assert_eq!(waypoint_action(x, y, 10.0), expected, "({x}, {y})");
        }
    }

    #[test]
    fn preprocessing_normalises_channels() {
        let img = RgbImage::new(170, 128, [255u8, 0, 124].repeat(170 * 128)).expect("image");
        let v = preprocess(&img).expect("preprocess");
        assert_eq!(v.len(), 3 * PLANE);
        assert!((v[0] - (1.0 - MEAN[0]) / STD[0]).abs() < 1e-4);
        assert!((v[PLANE] - (0.0 - MEAN[1]) / STD[1]).abs() < 1e-4);
        assert!((v[2 * PLANE + 17] - (124.0 / 255.0 - MEAN[2]) / STD[2]).abs() < 1e-4);
    }
}
