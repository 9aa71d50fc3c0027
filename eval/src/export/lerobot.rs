//! The LeRobot dataset layout (v2.1, no video), written: `meta/info.json` (features, fps,
//! counts, path templates), `meta/episodes.jsonl`, `meta/tasks.jsonl`, and one Parquet file
//! per episode, `data/chunk-000/episode_<i:06>.parquet`, a row per frame.
//!
//! A frame `t` of an episode of T actions: `observation.state` (the recorded state before
//! action t: the Panda's 9 joint positions and 9 velocities, then each actor's 13-vector in
//! name order, `meta/info.json` names every entry), `action` (the action, in the export's
//! control mode), `timestamp` (t / fps), `frame_index`, `episode_index`, `index` (over the
//! dataset), `task_index`, `next.reward`, `next.success` (of the state the action led to)
//! and `next.done` (the episode's last frame). Vectors are Parquet lists of float32.
//!
//! Parquet comes from Apache Arrow's `parquet` crate, through its low-level column writer
//! (no `arrow` feature, no compression codecs). The dataset is written into a temporary
//! folder beside the output and renamed at the end, so a failed export leaves nothing.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use parquet::basic::{ConvertedType, Repetition, Type as Physical};
use parquet::data_type::{BoolType, FloatType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

use super::Recorded;
use crate::EvalError;

/// The control frequency of every task (20 Hz control steps).
pub const FPS: usize = 20;
const CHUNK: &str = "chunk-000";

fn parquet_error(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> EvalError + '_ {
    move |e| EvalError::Encode {
        path: path.to_path_buf(),
        what: "Parquet",
        source: Box::new(e),
    }
}

/// The names of `observation.state`'s entries for an episode's actors.
fn state_names(actors: &[&String]) -> Vec<String> {
    let mut names: Vec<String> = (0..9).map(|i| format!("robot.qpos.{i}")).collect();
    names.extend((0..9).map(|i| format!("robot.qvel.{i}")));
    for actor in actors {
        for part in [
            "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz",
        ] {
            names.push(format!("{actor}.{part}"));
        }
    }
    names
}

fn list_of_floats(name: &str) -> parquet::errors::Result<Arc<Type>> {
    let element = Type::primitive_type_builder("element", Physical::FLOAT)
        .with_repetition(Repetition::REQUIRED)
        .build()?;
    let list = Type::group_type_builder("list")
        .with_repetition(Repetition::REPEATED)
        .with_fields(vec![Arc::new(element)])
        .build()?;
    Ok(Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::REQUIRED)
            .with_converted_type(ConvertedType::LIST)
            .with_fields(vec![Arc::new(list)])
            .build()?,
    ))
}

fn scalar(name: &str, physical: Physical) -> parquet::errors::Result<Arc<Type>> {
    Ok(Arc::new(
        Type::primitive_type_builder(name, physical)
            .with_repetition(Repetition::REQUIRED)
            .build()?,
    ))
}

/// One episode's columns, in schema order.
struct Columns {
    state: Vec<Vec<f32>>,
    action: Vec<Vec<f32>>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
    reward: Vec<f32>,
    success: Vec<bool>,
    done: Vec<bool>,
}

fn write_lists(
    column: &mut parquet::file::writer::SerializedColumnWriter<'_>,
    rows: &[Vec<f32>],
) -> parquet::errors::Result<()> {
    let values: Vec<f32> = rows.concat();
    let mut def = Vec::with_capacity(values.len());
    let mut rep = Vec::with_capacity(values.len());
    for row in rows {
        for k in 0..row.len() {
            def.push(1);
            rep.push(i16::from(k > 0));
        }
    }
    column
        .typed::<FloatType>()
        .write_batch(&values, Some(&def), Some(&rep))?;
    Ok(())
}

fn write_episode(path: &Path, c: &Columns) -> parquet::errors::Result<()> {
    let fields = vec![
        list_of_floats("observation.state")?,
        list_of_floats("action")?,
        scalar("timestamp", Physical::FLOAT)?,
        scalar("frame_index", Physical::INT64)?,
        scalar("episode_index", Physical::INT64)?,
        scalar("index", Physical::INT64)?,
        scalar("task_index", Physical::INT64)?,
        scalar("next.reward", Physical::FLOAT)?,
        scalar("next.success", Physical::BOOLEAN)?,
        scalar("next.done", Physical::BOOLEAN)?,
    ];
    let schema = Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()?,
    );
    let file = std::fs::File::create(path)?;
    let props = Arc::new(WriterProperties::builder().build());
    let mut writer = SerializedFileWriter::new(file, schema, props)?;
    let mut group = writer.next_row_group()?;
    let mut k = 0;
    while let Some(mut column) = group.next_column()? {
        match k {
            0 => write_lists(&mut column, &c.state)?,
            1 => write_lists(&mut column, &c.action)?,
            2 | 7 => {
                let values = if k == 2 { &c.timestamp } else { &c.reward };
                column
                    .typed::<FloatType>()
                    .write_batch(values, None, None)?;
            }
            3..=6 => {
                let values = [&c.frame_index, &c.episode_index, &c.index, &c.task_index][k - 3];
                column
                    .typed::<Int64Type>()
                    .write_batch(values, None, None)?;
            }
            _ => {
                let values = if k == 8 { &c.success } else { &c.done };
                column.typed::<BoolType>().write_batch(values, None, None)?;
            }
        }
        column.close()?;
        k += 1;
    }
    group.close()?;
    writer.close()?;
    Ok(())
}

/// Writes the dataset into `dir` (which must not exist or be empty); returns `dir`.
pub fn write(recorded: &Recorded, dir: &Path) -> Result<PathBuf, EvalError> {
    if dir.read_dir().is_ok_and(|mut d| d.next().is_some()) {
        return Err(EvalError::io(dir)(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "the LeRobot output folder is not empty",
        )));
    }
    let name = dir.file_name().unwrap_or_default().to_string_lossy();
    let tmp = dir.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let result = write_into(recorded, &tmp);
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
        return result.map(|_| dir.to_path_buf());
    }
    if dir.exists() {
        std::fs::remove_dir(dir).map_err(EvalError::io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(EvalError::io(dir))?;
    Ok(dir.to_path_buf())
}

fn write_into(recorded: &Recorded, root: &Path) -> Result<(), EvalError> {
    let file = &recorded.file;
    let data = root.join("data").join(CHUNK);
    let meta = root.join("meta");
    for d in [&data, &meta] {
        std::fs::create_dir_all(d).map_err(EvalError::io(d))?;
    }
    let task = format!("{} (scripted source demonstrations)", file.env_id);
    let mut index = 0i64;
    let mut episodes_jsonl = String::new();
    let mut names = Vec::new();
    let mut action_dim = 0;
    for (i, e) in file.episodes.iter().enumerate() {
        let actors: Vec<&String> = e.actors.keys().collect();
        names = state_names(&actors);
        action_dim = e.actions.first().map_or(0, Vec::len);
        let steps = e.len();
        let state_row = |t: usize| -> Vec<f32> {
            let r = &e.robot[t];
            let mut row: Vec<f64> = [&r.qpos[..], &r.qvel].concat();
            for a in &actors {
                let s = &e.actors[*a][t];
                row.extend([&s.pos[..], &s.quat, &s.lin_vel, &s.ang_vel].concat());
            }
            row.iter().map(|&v| v as f32).collect()
        };
        let columns = Columns {
            state: (0..steps).map(state_row).collect(),
            action: e
                .actions
                .iter()
                .map(|a| a.iter().map(|&v| v as f32).collect())
                .collect(),
            timestamp: (0..steps).map(|t| t as f32 / FPS as f32).collect(),
            frame_index: (0..steps as i64).collect(),
            episode_index: vec![i as i64; steps],
            index: (index..index + steps as i64).collect(),
            task_index: vec![0; steps],
            reward: e.rewards.iter().map(|&r| r as f32).collect(),
            success: e.success.clone(),
            done: (0..steps).map(|t| t + 1 == steps).collect(),
        };
        index += steps as i64;
        let path = data.join(format!("episode_{i:06}.parquet"));
        write_episode(&path, &columns).map_err(parquet_error(&path))?;
        episodes_jsonl += &format!(
            "{}\n",
            serde_json::json!({"episode_index": i, "tasks": [task], "length": steps})
        );
    }
    let n = file.episodes.len();
    let info = serde_json::json!({
        "codebase_version": "v2.1",
        "robot_type": file.episodes.first().map(|e| e.robot_name.clone()),
        "total_episodes": n,
        "total_frames": index,
        "total_tasks": 1,
        "total_videos": 0,
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": FPS,
        "splits": {"train": format!("0:{n}")},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": null,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [names.len()], "names": names},
            "action": {"dtype": "float32", "shape": [action_dim], "names": null},
            "timestamp": {"dtype": "float32", "shape": [1], "names": null},
            "frame_index": {"dtype": "int64", "shape": [1], "names": null},
            "episode_index": {"dtype": "int64", "shape": [1], "names": null},
            "index": {"dtype": "int64", "shape": [1], "names": null},
            "task_index": {"dtype": "int64", "shape": [1], "names": null},
            "next.reward": {"dtype": "float32", "shape": [1], "names": null},
            "next.success": {"dtype": "bool", "shape": [1], "names": null},
            "next.done": {"dtype": "bool", "shape": [1], "names": null},
        },
        "csa": recorded.metadata,
    });
    let write_text =
        |path: PathBuf, text: String| std::fs::write(&path, text).map_err(EvalError::io(path));
    let info_text = serde_json::to_string_pretty(&info)
        .map_err(EvalError::encode(meta.join("info.json"), "LeRobot info"))?;
    write_text(meta.join("info.json"), format!("{info_text}\n"))?;
    write_text(meta.join("episodes.jsonl"), episodes_jsonl)?;
    write_text(
        meta.join("tasks.jsonl"),
        format!("{}\n", serde_json::json!({"task_index": 0, "task": task})),
    )
}
