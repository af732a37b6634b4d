//! TensorBoard event files (`RUN_DIR/tb/events.out.tfevents.*`) of a run: every
//! `metrics.csv` column as a scalar against env steps (grouped as CleanRL's: `train/`,
//! `losses/`, `charts/`, `perf/`), each episode's return, fairness and energy against the
//! episode count, and the resolved configuration as text.
//!
//! The records are TensorFlow's: `u64 length, u32 masked CRC-32C of it, the bytes of an
//! `Event` protobuf, u32 masked CRC-32C of them`. The messages below mirror the fields of
//! `tensorflow/core/util/event.proto` and `summary.proto` that are written, encoded by `prost`;
//! checksums come from the `crc32c` crate.
//!
//! A resumed run starts a fresh event file replayed from the kept CSV rows (which the resume
//! has cut back to the checkpoint), and removes the old files, so no step appears twice.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use prost::Message;

/// The event file directory inside a run directory.
pub const TB_DIR: &str = "tb";

/// `tensorflow.Event` (the fields written).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// The x axis.
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// What the event carries.
    #[prost(oneof = "What", tags = "3, 5")]
    pub what: Option<What>,
}

/// `Event.what`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum What {
    /// The first event of a file: `brain.Event:2`.
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// Values.
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// The values.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// The series' name.
    #[prost(string, tag = "1")]
    pub tag: String,
    /// Which plugin shows it (text values need it).
    #[prost(message, optional, tag = "9")]
    pub metadata: Option<SummaryMetadata>,
    /// The value.
    #[prost(oneof = "Value", tags = "2, 8")]
    pub value: Option<Value>,
}

/// `Summary.Value.value`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Value {
    /// A scalar.
    #[prost(float, tag = "2")]
    SimpleValue(f32),
    /// A tensor (here: one string, for the text plugin).
    #[prost(message, tag = "8")]
    Tensor(TensorProto),
}

/// `tensorflow.SummaryMetadata`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryMetadata {
    /// The plugin.
    #[prost(message, optional, tag = "1")]
    pub plugin_data: Option<PluginData>,
}

/// `SummaryMetadata.PluginData`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PluginData {
    /// `text`.
    #[prost(string, tag = "1")]
    pub plugin_name: String,
}

/// `tensorflow.TensorProto` (a string tensor).
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorProto {
    /// `DT_STRING` = 7.
    #[prost(int32, tag = "1")]
    pub dtype: i32,
    /// The shape (a scalar: no dims).
    #[prost(message, optional, tag = "2")]
    pub tensor_shape: Option<TensorShape>,
    /// The strings.
    #[prost(bytes = "vec", repeated, tag = "8")]
    pub string_val: Vec<Vec<u8>>,
}

/// `tensorflow.TensorShapeProto`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TensorShape {
    /// Dimension sizes.
    #[prost(message, repeated, tag = "2")]
    pub dim: Vec<Dim>,
}

/// `TensorShapeProto.Dim`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Dim {
    /// Its size.
    #[prost(int64, tag = "1")]
    pub size: i64,
}

const DT_STRING: i32 = 7;

/// TensorFlow's masked CRC-32C of a record's parts.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// The TensorBoard tag of a `metrics.csv` column.
pub fn metric_tag(column: &str) -> String {
    let (group, name) = match column {
        "mean_return" => ("train", "return"),
        "mean_final_fairness" => ("train", "final_fairness"),
        "mean_fairness" => ("train", "fairness"),
        "mean_energy_kj" => ("train", "energy_kj"),
        "mean_altitude_m" => ("train", "altitude_m"),
        "mean_speed_mps" => ("train", "speed_mps"),
        "idle_fraction" | "unserved_users" | "episodes" => ("train", column),
        "pg_loss" => ("losses", "policy"),
        "v_loss" => ("losses", "value"),
        "entropy" => ("losses", "entropy"),
        "samples_per_s" | "gather_s" | "update_s" | "wall_s" | "train_s" | "eval_s" | "actors" => {
            ("perf", column)
        }
        c if c.starts_with("eval_") => ("eval", &c["eval_".len()..]),
        c if c.starts_with("policy_lag") => ("perf", c),
        _ => ("charts", column),
    };
    format!("{group}/{name}")
}

/// The per-episode columns of `episodes.csv` shown, and their tags.
pub const EPISODE_TAGS: [(&str, &str); 3] = [
    ("return", "episode/return"),
    ("final_fairness", "episode/final_fairness"),
    ("energy_kj", "episode/energy_kj"),
];

/// An open event file.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

/// Writing an event file failed.
#[derive(Debug, thiserror::Error)]
#[error("tensorboard {path}: {source}")]
pub struct TensorboardError {
    /// The file or directory.
    pub path: PathBuf,
    /// The underlying error.
    pub source: std::io::Error,
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// A new event file in `dir` (created), after removing the event files already there.
    pub fn create(dir: &Path) -> Result<Self, TensorboardError> {
        let err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TensorboardError { path, source }
        };
        fs::create_dir_all(dir).map_err(err(dir))?;
        for entry in fs::read_dir(dir).map_err(err(dir))? {
            let entry = entry.map_err(err(dir))?;
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
            {
                fs::remove_file(entry.path()).map_err(err(&entry.path()))?;
            }
        }
        let host = fs::read_to_string("/proc/sys/kernel/hostname")
            .map_or_else(|_| "localhost".to_string(), |h| h.trim().to_string());
        let path = dir.join(format!(
            "events.out.tfevents.{}.{host}.{}",
            now_s() as u64,
            std::process::id()
        ));
        let file = File::create(&path).map_err(err(&path))?;
        let mut w = Self {
            path,
            file: BufWriter::new(file),
        };
        w.write_event(&Event {
            wall_time: now_s(),
            step: 0,
            what: Some(What::FileVersion("brain.Event:2".into())),
        })?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write_event(&mut self, event: &Event) -> Result<(), TensorboardError> {
        let data = event.encode_to_vec();
        let len = (data.len() as u64).to_le_bytes();
        let mut record = Vec::with_capacity(data.len() + 16);
        record.extend_from_slice(&len);
        record.extend_from_slice(&masked_crc(&len).to_le_bytes());
        record.extend_from_slice(&data);
        record.extend_from_slice(&masked_crc(&data).to_le_bytes());
        // One write per record: a crash leaves whole records and at most a torn last one,
        // which TensorBoard's reader skips.
        self.file
            .write_all(&record)
            .map_err(|source| TensorboardError {
                path: self.path.clone(),
                source,
            })
    }

    /// Scalars `(tag, value)` at `step`, as one event.
    pub fn scalars(&mut self, step: i64, values: &[(String, f64)]) -> Result<(), TensorboardError> {
        let value = values
            .iter()
            .map(|(tag, v)| SummaryValue {
                tag: tag.clone(),
                metadata: None,
                value: Some(Value::SimpleValue(*v as f32)),
            })
            .collect();
        self.write_event(&Event {
            wall_time: now_s(),
            step,
            what: Some(What::Summary(Summary { value })),
        })
    }

    /// A text value (markdown) under `tag`.
    pub fn text(&mut self, step: i64, tag: &str, text: &str) -> Result<(), TensorboardError> {
        let value = SummaryValue {
            tag: tag.to_string(),
            metadata: Some(SummaryMetadata {
                plugin_data: Some(PluginData {
                    plugin_name: "text".into(),
                }),
            }),
            value: Some(Value::Tensor(TensorProto {
                dtype: DT_STRING,
                tensor_shape: Some(TensorShape { dim: vec![] }),
                string_val: vec![text.as_bytes().to_vec()],
            })),
        };
        self.write_event(&Event {
            wall_time: now_s(),
            step,
            what: Some(What::Summary(Summary { value: vec![value] })),
        })
    }

    /// Pushes what is written to the file (once per update).
    pub fn flush(&mut self) -> Result<(), TensorboardError> {
        self.file.flush().map_err(|source| TensorboardError {
            path: self.path.clone(),
            source,
        })
    }
}

/// The events of an event file, each record's checksums checked; a torn last record (a crash
/// mid-write) ends the list.
pub fn read_events(path: &Path) -> Result<Vec<Event>, TensorboardError> {
    let bytes = fs::read(path).map_err(|source| TensorboardError {
        path: path.to_path_buf(),
        source,
    })?;
    let corrupt = |what: &str| TensorboardError {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, what.to_string()),
    };
    let mut events = Vec::new();
    let mut rest = &bytes[..];
    while rest.len() >= 12 {
        let len_bytes = &rest[..8];
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes")) as usize;
        let crc = u32::from_le_bytes(rest[8..12].try_into().expect("4 bytes"));
        if crc != masked_crc(len_bytes) {
            return Err(corrupt("a record's length checksum does not match"));
        }
        if rest.len() < 12 + len + 4 {
            break;
        }
        let data = &rest[12..12 + len];
        let crc = u32::from_le_bytes(rest[12 + len..16 + len].try_into().expect("4 bytes"));
        if crc != masked_crc(data) {
            return Err(corrupt("a record's data checksum does not match"));
        }
        events.push(Event::decode(data).map_err(|_| corrupt("a record is not an Event"))?);
        rest = &rest[16 + len..];
    }
    Ok(events)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_crc32c_matches_tensorflows_reference() {
        // CRC-32C("123456789") = 0xE3069283 (the standard check value); TensorFlow's mask,
        // ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked by hand gives 0xC78AB0E5.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xC78A_B0E5);
    }

    #[test]
    fn columns_map_to_grouped_tags() {
        assert_eq!(metric_tag("mean_return"), "train/return");
        assert_eq!(metric_tag("pg_loss"), "losses/policy");
        assert_eq!(metric_tag("v_loss"), "losses/value");
        assert_eq!(metric_tag("approx_kl"), "charts/approx_kl");
        assert_eq!(metric_tag("samples_per_s"), "perf/samples_per_s");
        assert_eq!(metric_tag("policy_lag_max"), "perf/policy_lag_max");
        assert_eq!(metric_tag("eval_return"), "eval/return");
        assert_eq!(metric_tag("eval_final_fairness"), "eval/final_fairness");
        assert_eq!(metric_tag("eval_s"), "perf/eval_s");
    }

    #[test]
    fn records_read_back_and_a_torn_last_record_is_dropped() {
        let dir = std::env::temp_dir().join(format!("swarmrl-tb-unit-{}", std::process::id()));
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(
            640,
            &[("train/return".into(), 1.5), ("losses/value".into(), -0.25)],
        )
        .unwrap();
        w.text(0, "config", "[env]\nnum_users = 9").unwrap();
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        let events = read_events(&path).unwrap();
        assert_eq!(events.len(), 3);
        assert_eq!(
            events[0].what,
            Some(What::FileVersion("brain.Event:2".into()))
        );
        assert_eq!(events[1].step, 640);
        let Some(What::Summary(s)) = &events[1].what else {
            panic!("a summary")
        };
        assert_eq!(s.value[1].tag, "losses/value");
        assert_eq!(s.value[1].value, Some(Value::SimpleValue(-0.25)));
        // Tear the last record: the others still read.
        let bytes = fs::read(&path).unwrap();
        fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert_eq!(read_events(&path).unwrap().len(), 2);
        // A second writer in the directory replaces the file.
        let w = EventWriter::create(&dir).unwrap();
        let files = fs::read_dir(&dir).unwrap().count();
        assert_eq!(files, 1, "{:?}", w.path());
        let _ = fs::remove_dir_all(&dir);
    }
}
