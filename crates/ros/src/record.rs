//! ROS 2 bags in MCAP: the [`Recorder`].
//!
//! The file follows the MCAP registry's ROS 2 profile: header profile `ros2`, one schema per
//! message type named `pkg/msg/Name` with encoding `ros2msg` and the full definition
//! ([`crate::MsgDef::definition`]), one channel per topic with message encoding `cdr`, message
//! data the CDR payload with its encapsulation header (what `rosbag2`'s MCAP plugin writes).
//! Log and publish times are the message's simulation time in nanoseconds.
//!
//! Chunks are zstd-compressed on the calling thread (`compression_threads(0)`), so the same
//! run gives the same bytes. The file is written to `<path>.tmp` and renamed onto `path` by
//! [`Recorder::finish`]; a recorder dropped without `finish` leaves no file at `path`.

use crate::cdr;
use crate::error::{Error, Result};
use crate::msg::builtin_interfaces::Time;
use crate::msg::{Message, MsgDef};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RecordSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// File size (bytes).
    pub bytes: u64,
    /// First and last log time (ns of simulation time); `None` if empty.
    pub time_range_ns: Option<(u64, u64)>,
}

struct Channel {
    id: u16,
    type_name: String,
    sequence: u32,
    count: u64,
}

/// Writes ROS 2 messages to an MCAP file (module doc).
pub struct Recorder {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    tmp: PathBuf,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<String, Channel>,
    range: Option<(u64, u64)>,
}

fn mcap_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Mcap {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

impl Recorder {
    /// Starts a recording that [`Recorder::finish`] will place at `path`.
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let mut tmp = path.clone().into_os_string();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let file = File::create(&tmp).map_err(|source| Error::Io {
            path: tmp.clone(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("vservo-ros ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .create(BufWriter::new(file))
            .map_err(|e| mcap_err(&tmp, e))?;
        Ok(Self {
            writer: Some(writer),
            path,
            tmp,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            range: None,
        })
    }

    /// Records `msg` on `topic` at simulation time `stamp`. A topic keeps the type it was
    /// first written with; another type is an error.
    pub fn write<M: Message>(&mut self, topic: &str, stamp: Time, msg: &M) -> Result<()> {
        let payload = cdr::encode(msg)?;
        self.write_cdr(topic, M::DEF, stamp, &payload)
    }

    /// Records an already encoded CDR payload (with its encapsulation header) of type `def`.
    pub fn write_cdr(
        &mut self,
        topic: &str,
        def: &'static MsgDef,
        stamp: Time,
        payload: &[u8],
    ) -> Result<()> {
        let log_time = u64::try_from(stamp.nanos()).map_err(|_| {
            Error::Recorder(format!(
                "topic {topic}: negative time {} s cannot be recorded",
                stamp.seconds()
            ))
        })?;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Recorder("the recording is already finished".into()))?;
        let type_name = def.type_name();
        if !self.channels.contains_key(topic) {
            let schema = match self.schemas.get(&type_name) {
                Some(&id) => id,
                None => {
                    let id = writer
                        .add_schema(&type_name, "ros2msg", def.definition().as_bytes())
                        .map_err(|e| mcap_err(&self.tmp, e))?;
                    self.schemas.insert(type_name.clone(), id);
                    id
                }
            };
            let id = writer
                .add_channel(schema, topic, "cdr", &BTreeMap::new())
                .map_err(|e| mcap_err(&self.tmp, e))?;
            self.channels.insert(
                topic.to_string(),
                Channel {
                    id,
                    type_name: type_name.clone(),
                    sequence: 0,
                    count: 0,
                },
            );
        }
        let Some(ch) = self.channels.get_mut(topic) else {
            return Err(Error::Recorder(format!("topic {topic} has no channel")));
        };
        if ch.type_name != type_name {
            return Err(Error::Recorder(format!(
                "topic {topic} carries {}, not {type_name}",
                ch.type_name
            )));
        }
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch.id,
                    sequence: ch.sequence,
                    log_time,
                    publish_time: log_time,
                },
                payload,
            )
            .map_err(|e| mcap_err(&self.tmp, e))?;
        ch.sequence = ch.sequence.wrapping_add(1);
        ch.count += 1;
        self.range = Some(match self.range {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
        Ok(())
    }

    /// Messages recorded so far on `topic`.
    #[must_use]
    pub fn count(&self, topic: &str) -> u64 {
        self.channels.get(topic).map_or(0, |c| c.count)
    }

    /// Writes the summary and index, flushes, and renames the file onto its path.
    pub fn finish(mut self) -> Result<RecordSummary> {
        let mut writer = self
            .writer
            .take()
            .ok_or_else(|| Error::Recorder("the recording is already finished".into()))?;
        writer.finish().map_err(|e| mcap_err(&self.tmp, e))?;
        let buf = writer.into_inner();
        let file = buf
            .into_inner()
            .map_err(|e| mcap_err(&self.tmp, e.error()))?;
        file.sync_all().map_err(|source| Error::Io {
            path: self.tmp.clone(),
            source,
        })?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|source| Error::Io {
            path: self.path.clone(),
            source,
        })?;
        let bytes = std::fs::metadata(&self.path)
            .map_err(|source| Error::Io {
                path: self.path.clone(),
                source,
            })?
            .len();
        Ok(RecordSummary {
            path: self.path.clone(),
            messages: self
                .channels
                .iter()
                .map(|(t, c)| (t.clone(), c.count))
                .collect(),
            bytes,
            time_range_ns: self.range,
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            // Not finished: leave nothing behind at the final path.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::msg::geometry_msgs::{Twist, TwistStamped, Vector3};
    use crate::msg::std_msgs::Header;

    fn twist(t: f64) -> TwistStamped {
        TwistStamped {
            header: Header::new(Time::from_seconds(t), "cam"),
            twist: Twist {
                linear: Vector3 {
                    x: t,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3::default(),
            },
        }
    }

    fn record(path: &Path) -> RecordSummary {
        let mut r = Recorder::create(path).unwrap();
        for i in 0..50 {
            let t = f64::from(i) / 30.0;
            r.write("/twist", Time::from_seconds(t), &twist(t)).unwrap();
        }
        r.finish().unwrap()
    }

    #[test]
    fn same_messages_same_bytes_and_read_back() {
        let dir = std::env::temp_dir().join(format!("vservo-ros-rec-{}", std::process::id()));
        let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
        let s = record(&a);
        record(&b);
        assert_eq!(s.messages["/twist"], 50);
        let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert_eq!(ba, bb);
        let mut n = 0;
        for m in mcap::MessageStream::new(&ba).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, "/twist");
            assert_eq!(m.channel.message_encoding, "cdr");
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.name, "geometry_msgs/msg/TwistStamped");
            assert_eq!(schema.encoding, "ros2msg");
            let msg: TwistStamped = cdr::decode(&m.data).unwrap();
            assert_eq!(msg, twist(f64::from(n) / 30.0));
            assert_eq!(m.log_time, msg.header.stamp.nanos() as u64);
            n += 1;
        }
        assert_eq!(n, 50);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_topic_keeps_its_type_and_unfinished_files_vanish() {
        let dir = std::env::temp_dir().join(format!("vservo-ros-rec2-{}", std::process::id()));
        let path = dir.join("x.mcap");
        let mut r = Recorder::create(&path).unwrap();
        r.write("/a", Time::default(), &twist(0.0)).unwrap();
        let e = r
            .write("/a", Time::default(), &Time::default())
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("carries geometry_msgs/msg/TwistStamped"),
            "{e}"
        );
        drop(r);
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
