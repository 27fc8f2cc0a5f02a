//! The VLN-CE R2R-CE episode format (Habitat `VLNEpisode` JSON), its ground-truth
//! companion file, readers, writers, validation and heading helpers.
//!
//! Episode file (`{split}.json.gz`):
//! `{"episodes": [Episode, ...], "instruction_vocab": {...}}` where the vocabulary is
//! optional and kept as a raw JSON value. Ground-truth file (`{split}_gt.json.gz`): a map
//! from the episode id *as a string* to [`GtEntry`].
//!
//! Unknown fields are tolerated and preserved (in the `extra` maps) so that a file read
//! and written again keeps what this crate does not model.
//!
//! Readers detect gzip by its magic bytes (`1f 8b`), not by the file extension, and bound
//! the decompressed size ([`ReadOptions::max_bytes`]). Writers gzip when the path ends in
//! `.gz`.
//!
//! Headings follow Habitat: the agent's rotation is a quaternion `[x, y, z, w]` about
//! +y, `[0, sin(θ/2), 0, cos(θ/2)]` for yaw θ, and the agent looks along -z at θ = 0, so
//! its forward direction is `(-sin θ, 0, -cos θ)`.

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::error::{EpisodesError, Result};

/// Default bound on the decompressed size of a file: 256 MiB.
pub const DEFAULT_MAX_BYTES: u64 = 256 * 1024 * 1024;

/// Tolerance for the start-rotation checks (unit norm, rotation about y only).
pub const QUATERNION_TOLERANCE: f32 = 1e-3;

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// An identifier that the files spell as an integer (R2R-CE) or as a string (other
/// Habitat datasets).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Id {
    Int(u64),
    Str(String),
}

impl fmt::Display for Id {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Id::Int(n) => write!(f, "{n}"),
            Id::Str(s) => f.write_str(s),
        }
    }
}

/// An episode's id. Its `Display` form is the key of the ground-truth map.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct EpisodeId(pub Id);

impl fmt::Display for EpisodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl From<u64> for EpisodeId {
    fn from(n: u64) -> Self {
        EpisodeId(Id::Int(n))
    }
}

/// The id of the R2R trajectory an episode's instruction was written for (R2R has three
/// instructions per trajectory).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct TrajectoryId(pub Id);

impl fmt::Display for TrajectoryId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl From<u64> for TrajectoryId {
    fn from(n: u64) -> Self {
        TrajectoryId(Id::Int(n))
    }
}

/// A navigation goal: reach within `radius` metres of `position`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    pub position: [f32; 3],
    pub radius: f32,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// `info` of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInfo {
    /// Geodesic start-to-goal distance, metres.
    pub geodesic_distance: f32,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// The natural-language instruction of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instruction {
    pub instruction_text: String,
    /// Token ids (vocabulary or BERT indices, padded with 0), when present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_tokens: Option<Vec<i64>>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// One R2R-CE episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    pub episode_id: EpisodeId,
    pub trajectory_id: TrajectoryId,
    /// E.g. `mp3d/<scan>/<scan>.glb`.
    pub scene_id: String,
    pub start_position: [f32; 3],
    /// Quaternion `[x, y, z, w]`.
    pub start_rotation: [f32; 4],
    pub info: EpisodeInfo,
    pub goals: Vec<Goal>,
    pub instruction: Instruction,
    /// The R2R reference path (the graph nodes), start to goal.
    pub reference_path: Vec<[f32; 3]>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A whole episode file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeFile {
    pub episodes: Vec<Episode>,
    /// The vocabulary object, kept verbatim.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_vocab: Option<Value>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A discrete VLN-CE action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum Action {
    Stop = 0,
    Forward = 1,
    Left = 2,
    Right = 3,
}

impl TryFrom<u8> for Action {
    type Error = String;
    fn try_from(v: u8) -> std::result::Result<Self, String> {
        match v {
            0 => Ok(Action::Stop),
            1 => Ok(Action::Forward),
            2 => Ok(Action::Left),
            3 => Ok(Action::Right),
            other => Err(format!(
                "invalid action {other} (expected 0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT)"
            )),
        }
    }
}

impl From<Action> for u8 {
    fn from(a: Action) -> u8 {
        a as u8
    }
}

/// The ground truth of one episode: the shortest-path follower's locations and actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtEntry {
    pub locations: Vec<[f32; 3]>,
    pub actions: Vec<Action>,
    pub forward_steps: u32,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A ground-truth file: episode id (as a string) to its entry.
pub type GroundTruth = BTreeMap<String, GtEntry>;

/// Options for the readers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Upper bound on the (decompressed) content size in bytes.
    pub max_bytes: u64,
    /// Run validation after parsing.
    pub validate: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_bytes: DEFAULT_MAX_BYTES,
            validate: true,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Headings

/// Habitat quaternion `[x, y, z, w]` for a rotation of `yaw` radians about +y.
pub fn yaw_to_quaternion(yaw: f32) -> [f32; 4] {
    let half = yaw * 0.5;
    [0.0, half.sin(), 0.0, half.cos()]
}

/// The yaw (radians, in (-π, π]) of a rotation about +y. `q` and `-q` give the same yaw.
/// Any x/z component is ignored; see [`Episode::validate`] for the check.
pub fn quaternion_to_yaw(q: [f32; 4]) -> f32 {
    let yaw = 2.0 * q[1].atan2(q[3]);
    wrap_angle(yaw)
}

/// The horizontal forward direction of an agent with heading `yaw`: (-sin θ, 0, -cos θ).
pub fn forward_from_yaw(yaw: f32) -> [f32; 3] {
    [-yaw.sin(), 0.0, -yaw.cos()]
}

/// The yaw whose forward direction points along the horizontal part of `dir`.
pub fn yaw_from_direction(dir: [f32; 3]) -> f32 {
    (-dir[0]).atan2(-dir[2])
}

/// Wrap an angle into (-π, π].
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut r = a.rem_euclid(TAU);
    if r > PI {
        r -= TAU;
    }
    r
}

// ---------------------------------------------------------------------------------------
// Validation

fn invalid(
    id: &dyn fmt::Display,
    field: impl Into<String>,
    reason: impl Into<String>,
) -> EpisodesError {
    EpisodesError::Invalid {
        episode_id: id.to_string(),
        field: field.into(),
        reason: reason.into(),
    }
}

fn check_finite(id: &dyn fmt::Display, field: &str, values: &[f32]) -> Result<()> {
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(invalid(id, field, format!("non-finite number {v}")));
    }
    Ok(())
}

impl Episode {
    /// The start heading, radians.
    pub fn start_yaw(&self) -> f32 {
        quaternion_to_yaw(self.start_rotation)
    }

    /// The ground-truth entry of this episode, if `gt` has one.
    pub fn ground_truth<'a>(&self, gt: &'a GroundTruth) -> Option<&'a GtEntry> {
        gt.get(&self.episode_id.to_string())
    }

    /// Check the invariants: finite numbers, a unit quaternion about y, at least one
    /// goal and every goal radius positive, a non-empty instruction and scene id.
    pub fn validate(&self) -> Result<()> {
        let id = &self.episode_id;
        if self.scene_id.trim().is_empty() {
            return Err(invalid(id, "scene_id", "empty"));
        }
        check_finite(id, "start_position", &self.start_position)?;
        check_finite(id, "start_rotation", &self.start_rotation)?;
        let [x, y, z, w] = self.start_rotation;
        if x.abs() > QUATERNION_TOLERANCE || z.abs() > QUATERNION_TOLERANCE {
            return Err(invalid(
                id,
                "start_rotation",
                format!("not a rotation about y: x = {x}, z = {z}"),
            ));
        }
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if (norm - 1.0).abs() > QUATERNION_TOLERANCE {
            return Err(invalid(
                id,
                "start_rotation",
                format!("norm {norm} is not 1"),
            ));
        }
        let g = self.info.geodesic_distance;
        if !g.is_finite() || g < 0.0 {
            return Err(invalid(
                id,
                "info.geodesic_distance",
                format!("must be finite and >= 0, got {g}"),
            ));
        }
        if self.goals.is_empty() {
            return Err(invalid(id, "goals", "no goal"));
        }
        for (i, goal) in self.goals.iter().enumerate() {
            check_finite(id, &format!("goals[{i}].position"), &goal.position)?;
            if !goal.radius.is_finite() || goal.radius <= 0.0 {
                return Err(invalid(
                    id,
                    format!("goals[{i}].radius"),
                    format!("must be finite and > 0, got {}", goal.radius),
                ));
            }
        }
        if self.instruction.instruction_text.trim().is_empty() {
            return Err(invalid(id, "instruction.instruction_text", "empty"));
        }
        for (i, p) in self.reference_path.iter().enumerate() {
            check_finite(id, &format!("reference_path[{i}]"), p)?;
        }
        Ok(())
    }
}

impl EpisodeFile {
    /// Validate every episode and check that episode ids are unique.
    pub fn validate(&self) -> Result<()> {
        let mut seen = HashSet::new();
        for e in &self.episodes {
            e.validate()?;
            if !seen.insert(&e.episode_id) {
                return Err(invalid(&e.episode_id, "episode_id", "duplicate id"));
            }
        }
        Ok(())
    }
}

impl GtEntry {
    /// Check the invariants: finite, non-empty locations, non-empty actions.
    /// (Action values outside 0..=3 are rejected while parsing, naming the episode.)
    pub fn validate(&self, episode_id: &str) -> Result<()> {
        if self.locations.is_empty() {
            return Err(invalid(&episode_id, "locations", "empty"));
        }
        for (i, p) in self.locations.iter().enumerate() {
            check_finite(&episode_id, &format!("locations[{i}]"), p)?;
        }
        if self.actions.is_empty() {
            return Err(invalid(&episode_id, "actions", "empty"));
        }
        Ok(())
    }
}

/// Validate every entry of a ground-truth map.
pub fn validate_ground_truth(gt: &GroundTruth) -> Result<()> {
    gt.iter().try_for_each(|(id, e)| e.validate(id))
}

// ---------------------------------------------------------------------------------------
// Reading

/// Read a file's content, transparently gunzipping (detected by magic bytes) and
/// refusing content larger than `max_bytes`.
pub fn read_bounded(path: &Path, max_bytes: u64) -> Result<Vec<u8>> {
    let file = File::open(path).map_err(|source| EpisodesError::Io {
        path: path.to_path_buf(),
        action: "open",
        source,
    })?;
    let mut reader = BufReader::new(file);
    let head = reader.fill_buf().map_err(|source| EpisodesError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })?;
    let gzipped = head.starts_with(&GZIP_MAGIC);
    let mut out = Vec::new();
    let limit = max_bytes.saturating_add(1);
    if gzipped {
        flate2::bufread::MultiGzDecoder::new(reader)
            .take(limit)
            .read_to_end(&mut out)
            .map_err(|source| EpisodesError::Gzip {
                path: path.to_path_buf(),
                source,
            })?;
    } else {
        reader
            .take(limit)
            .read_to_end(&mut out)
            .map_err(|source| EpisodesError::Io {
                path: path.to_path_buf(),
                action: "read",
                source,
            })?;
    }
    if out.len() as u64 > max_bytes {
        return Err(EpisodesError::TooLarge {
            path: path.to_path_buf(),
            limit: max_bytes,
        });
    }
    Ok(out)
}

fn json_kind(e: &serde_json::Error) -> &'static str {
    match e.classify() {
        serde_json::error::Category::Io => "I/O error",
        serde_json::error::Category::Syntax => "invalid JSON",
        serde_json::error::Category::Data => "unexpected JSON content",
        serde_json::error::Category::Eof => "truncated JSON",
    }
}

fn json_error(path: &Path, e: &serde_json::Error, json_path: Option<String>) -> EpisodesError {
    let mut location = format!("line {} column {}", e.line(), e.column());
    if let Some(p) = json_path {
        location = format!("{p} ({location})");
    }
    EpisodesError::Json {
        path: path.to_path_buf(),
        kind: json_kind(e),
        location,
        message: strip_location(e),
    }
}

/// serde_json's message without its trailing " at line L column C".
fn strip_location(e: &serde_json::Error) -> String {
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    match full.strip_suffix(&suffix) {
        Some(s) => s.to_string(),
        None => full,
    }
}

/// The first error deserialising `v` as `T`, if any.
fn type_error<T: DeserializeOwned>(v: &Value) -> Option<String> {
    T::deserialize(v).err().map(|e| strip_location(&e))
}

fn episode_field_error(name: &str, v: &Value) -> Option<String> {
    match name {
        "episode_id" => type_error::<EpisodeId>(v),
        "trajectory_id" => type_error::<TrajectoryId>(v),
        "scene_id" => type_error::<String>(v),
        "start_position" => type_error::<[f32; 3]>(v),
        "start_rotation" => type_error::<[f32; 4]>(v),
        "info" => type_error::<EpisodeInfo>(v),
        "goals" => type_error::<Vec<Goal>>(v),
        "instruction" => type_error::<Instruction>(v),
        "reference_path" => type_error::<Vec<[f32; 3]>>(v),
        _ => None,
    }
}

fn gt_field_error(name: &str, v: &Value) -> Option<String> {
    match name {
        "locations" => type_error::<Vec<[f32; 3]>>(v),
        "actions" => type_error::<Vec<Action>>(v),
        "forward_steps" => type_error::<u32>(v),
        _ => None,
    }
}

/// Find the JSON path of the first shape error in an episode file (slow path, only run
/// after a failed parse).
fn locate_episode_error(bytes: &[u8]) -> Option<(String, String)> {
    let root: Value = serde_json::from_slice(bytes).ok()?;
    let episodes = match root.get("episodes") {
        Some(Value::Array(a)) => a,
        Some(_) => return Some(("episodes".into(), "expected an array".into())),
        None => return Some(("$".into(), "missing field `episodes`".into())),
    };
    for (i, ep) in episodes.iter().enumerate() {
        let Err(whole) = Episode::deserialize(ep) else {
            continue;
        };
        let id = ep
            .get("episode_id")
            .map(|v| format!(" (episode_id {v})"))
            .unwrap_or_default();
        if let Value::Object(fields) = ep {
            for (name, v) in fields {
                if let Some(msg) = episode_field_error(name, v) {
                    return Some((format!("episodes[{i}].{name}{id}"), msg));
                }
            }
        }
        return Some((format!("episodes[{i}]{id}"), strip_location(&whole)));
    }
    None
}

fn locate_gt_error(bytes: &[u8]) -> Option<(String, String)> {
    let root: Value = serde_json::from_slice(bytes).ok()?;
    let Value::Object(entries) = root else {
        return Some(("$".into(), "expected an object keyed by episode id".into()));
    };
    for (key, entry) in &entries {
        let Err(whole) = GtEntry::deserialize(entry) else {
            continue;
        };
        if let Value::Object(fields) = entry {
            for (name, v) in fields {
                if let Some(msg) = gt_field_error(name, v) {
                    return Some((format!("[\"{key}\"].{name} (episode {key})"), msg));
                }
            }
        }
        return Some((
            format!("[\"{key}\"] (episode {key})"),
            strip_location(&whole),
        ));
    }
    None
}

fn parse_with_locator<T: DeserializeOwned>(
    path: &Path,
    bytes: &[u8],
    locate: fn(&[u8]) -> Option<(String, String)>,
) -> Result<T> {
    serde_json::from_slice(bytes).map_err(|e| {
        if e.classify() == serde_json::error::Category::Data
            && let Some((json_path, msg)) = locate(bytes)
        {
            let mut err = json_error(path, &e, Some(json_path));
            if let EpisodesError::Json { message, .. } = &mut err {
                *message = msg;
            }
            return err;
        }
        json_error(path, &e, None)
    })
}

/// Parse episode-file content already in memory; `path` is only used in errors.
pub fn parse_episodes(path: &Path, bytes: &[u8], validate: bool) -> Result<EpisodeFile> {
    let file: EpisodeFile = parse_with_locator(path, bytes, locate_episode_error)?;
    if validate {
        file.validate()?;
    }
    Ok(file)
}

/// Parse ground-truth content already in memory; `path` is only used in errors.
pub fn parse_ground_truth(path: &Path, bytes: &[u8], validate: bool) -> Result<GroundTruth> {
    let gt: GroundTruth = parse_with_locator(path, bytes, locate_gt_error)?;
    if validate {
        validate_ground_truth(&gt)?;
    }
    Ok(gt)
}

/// Read and validate an episode file (gzipped or plain) with default options.
pub fn read_episodes(path: impl AsRef<Path>) -> Result<EpisodeFile> {
    read_episodes_with(path, &ReadOptions::default())
}

/// Read an episode file with explicit options.
pub fn read_episodes_with(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<EpisodeFile> {
    let path = path.as_ref();
    let bytes = read_bounded(path, opts.max_bytes)?;
    parse_episodes(path, &bytes, opts.validate)
}

/// Read and validate a ground-truth file (gzipped or plain) with default options.
pub fn read_ground_truth(path: impl AsRef<Path>) -> Result<GroundTruth> {
    read_ground_truth_with(path, &ReadOptions::default())
}

/// Read a ground-truth file with explicit options.
pub fn read_ground_truth_with(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<GroundTruth> {
    let path = path.as_ref();
    let bytes = read_bounded(path, opts.max_bytes)?;
    parse_ground_truth(path, &bytes, opts.validate)
}

// ---------------------------------------------------------------------------------------
// Writing

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let io_err = |action: &'static str| {
        move |source| EpisodesError::Io {
            path: path.to_path_buf(),
            action,
            source,
        }
    };
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let file = File::create(&tmp).map_err(io_err("create"))?;
    let gz = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    let result = (|| -> Result<()> {
        let to_io = |e: serde_json::Error| std::io::Error::other(e);
        if gz {
            let mut enc =
                flate2::write::GzEncoder::new(BufWriter::new(file), flate2::Compression::default());
            serde_json::to_writer(&mut enc, value)
                .map_err(to_io)
                .map_err(io_err("write"))?;
            let mut inner = enc.finish().map_err(io_err("write"))?;
            inner.flush().map_err(io_err("write"))?;
        } else {
            let mut w = BufWriter::new(file);
            serde_json::to_writer(&mut w, value)
                .map_err(to_io)
                .map_err(io_err("write"))?;
            w.flush().map_err(io_err("write"))?;
        }
        std::fs::rename(&tmp, path).map_err(io_err("rename"))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Write an episode file (gzipped when the path ends in `.gz`), atomically via a
/// temporary sibling file.
pub fn write_episodes(path: impl AsRef<Path>, file: &EpisodeFile) -> Result<()> {
    write_json(path.as_ref(), file)
}

/// Write a ground-truth file (gzipped when the path ends in `.gz`).
pub fn write_ground_truth(path: impl AsRef<Path>, gt: &GroundTruth) -> Result<()> {
    write_json(path.as_ref(), gt)
}
