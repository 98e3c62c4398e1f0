//! The MCAP scene store: any scene set written once, read back fast and exactly.
//!
//! Layout (see `docs/scene-store.md`): profile `bench-scenes`, three channels with JSON
//! messages and JSON-Schema schemas —
//! - `/bench/map` (`bench.Map`): one message per distinct map, before the first scene using it;
//! - `/bench/scene` (`bench.SceneHeader`): one per scene, before its frames;
//! - `/bench/frame` (`bench.Frame`): the scene's frames in order.
//!
//! Message `log_time` puts scene *k* in the window [k·100 s, (k+1)·100 s) plus the frame's own
//! timestamp, so a viewer plays scenes one after another; the true timestamps are in the
//! messages. A metadata record `bench.scene_set` holds the format version and scene count.
//! Files are written to `NAME.tmp` and renamed when complete, so a reader never sees half a file.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::map::Map;
use crate::model::{Extent, Frame, Scene, SceneOrigin};
use crate::SceneError;

/// Version of the layout described above.
pub const STORE_FORMAT_VERSION: u32 = 1;
const TOPIC_MAP: &str = "/bench/map";
const TOPIC_SCENE: &str = "/bench/scene";
const TOPIC_FRAME: &str = "/bench/frame";
const PROFILE: &str = "bench-scenes";
/// Nanoseconds of log time reserved for each scene.
const SCENE_SLOT_NS: u64 = 100_000_000_000;

/// The per-scene record of `/bench/scene`.
#[derive(Debug, Serialize, Deserialize)]
struct SceneHeader {
    id: String,
    origin: SceneOrigin,
    dt_s: f64,
    ego_extent: Extent,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ego_track_id: Option<u64>,
    map_id: String,
    frames: usize,
}

/// The record of `/bench/frame`.
#[derive(Debug, Serialize, Deserialize)]
struct FrameRecord {
    scene: String,
    index: usize,
    frame: Frame,
}

const SCENE_SCHEMA: &str = r##"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"bench.SceneHeader",
"type":"object","required":["id","origin","dt_s","ego_extent","map_id","frames"],
"properties":{"id":{"type":"string"},"origin":{"type":"object","description":"{kind: generated, version, split, index} or {kind: log, dataset, file}"},
"dt_s":{"type":"number","description":"time between frames, s"},
"ego_extent":{"type":"object","properties":{"length_m":{"type":"number"},"width_m":{"type":"number"}}},
"ego_track_id":{"type":"integer","description":"the ego's track id where the source logs the ego as a track (optional)"},
"map_id":{"type":"string","description":"id of a /bench/map message written earlier"},
"frames":{"type":"integer","description":"number of /bench/frame messages that follow"}}}"##;

const FRAME_SCHEMA: &str = r##"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"bench.Frame",
"type":"object","required":["scene","index","frame"],
"properties":{"scene":{"type":"string"},"index":{"type":"integer"},
"frame":{"type":"object","required":["timestamp_s","ego","agents","traffic_lights"],"properties":{
"timestamp_s":{"type":"number"},
"ego":{"type":"object","properties":{"position":{"$ref":"#/$defs/point"},"yaw_rad":{"type":"number"},"speed_mps":{"type":"number"}}},
"agents":{"type":"array","items":{"type":"object","properties":{"track_id":{"type":"integer"},
"kind":{"enum":["car","bus","truck","cyclist","pedestrian","other"]},"centroid":{"$ref":"#/$defs/point"},
"yaw_rad":{"type":"number"},"extent":{"type":"object","properties":{"length_m":{"type":"number"},"width_m":{"type":"number"}}},
"velocity_mps":{"$ref":"#/$defs/point"}}}},
"traffic_lights":{"type":"array","items":{"type":"object","properties":{"lane":{"type":"integer"},"state":{"enum":["red","yellow","green","unknown"]}}}}}}},
"$defs":{"point":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}}}}"##;

const MAP_SCHEMA: &str = r##"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"bench.Map",
"type":"object","required":["id","lanes","crosswalks","stop_lines"],
"properties":{"id":{"type":"string"},
"lanes":{"type":"array","items":{"type":"object","properties":{"id":{"type":"integer","description":"index in lanes"},
"source_id":{"type":"string"},"centerline":{"type":"array"},"left_boundary":{"type":"array"},"right_boundary":{"type":"array"},
"successors":{"type":"array","items":{"type":"integer"}},"predecessors":{"type":"array","items":{"type":"integer"}},
"left_neighbours":{"type":"array","items":{"type":"integer"}},"right_neighbours":{"type":"array","items":{"type":"integer"}},
"traffic_control":{"enum":["none","signal","stop","yield"]},"in_junction":{"type":"boolean"},"speed_limit_mps":{"type":["number","null"]}}}},
"crosswalks":{"type":"array","items":{"type":"object","properties":{"polygon":{"type":"array"}}}},
"stop_lines":{"type":"array","items":{"type":"object","properties":{"line":{"type":"array"},"lanes":{"type":"array"}}}}}}"##;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SceneError + '_ {
    move |source| SceneError::Io { path: path.to_path_buf(), source }
}

fn corrupt(path: &Path, what: impl Into<String>) -> SceneError {
    SceneError::Corrupt { path: path.to_path_buf(), what: what.into() }
}

/// Writes scenes to an MCAP file, atomically (the file appears only when finished).
pub struct SceneWriter {
    path: PathBuf,
    /// The temporary file written (removed unless `finish` moved it into place).
    guard: crate::atomic::TempFile,
    writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 3],
    maps_written: HashSet<String>,
    scenes: u64,
}

impl SceneWriter {
    /// Starts writing `path` (through `path.tmp`).
    pub fn create(path: &Path) -> Result<Self, SceneError> {
        let guard = crate::atomic::TempFile::for_target(path).map_err(io_err(path))?;
        let tmp = guard.path().to_path_buf();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let file = File::create(&tmp).map_err(io_err(&tmp))?;
        let mcap_err = |e: mcap::McapError| corrupt(&tmp, format!("writing MCAP: {e}"));
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("bench-scenarios {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut channels = [0u16; 3];
        for (k, (name, schema, topic)) in [
            ("bench.Map", MAP_SCHEMA, TOPIC_MAP),
            ("bench.SceneHeader", SCENE_SCHEMA, TOPIC_SCENE),
            ("bench.Frame", FRAME_SCHEMA, TOPIC_FRAME),
        ]
        .into_iter()
        .enumerate()
        {
            let sid = writer.add_schema(name, "jsonschema", schema.as_bytes()).map_err(mcap_err)?;
            channels[k] = writer.add_channel(sid, topic, "json", &BTreeMap::new()).map_err(mcap_err)?;
        }
        Ok(SceneWriter { path: path.to_path_buf(), guard, writer, channels, maps_written: HashSet::new(), scenes: 0 })
    }

    fn put(&mut self, channel: usize, seq: u32, time_ns: u64, data: &[u8]) -> Result<(), SceneError> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[channel],
            sequence: seq,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| corrupt(self.guard.path(), format!("writing MCAP: {e}")))
    }

    /// Appends one scene (and its map, the first time that map is seen).
    pub fn write(&mut self, scene: &Scene) -> Result<(), SceneError> {
        let base = self.scenes * SCENE_SLOT_NS;
        if self.maps_written.insert(scene.map.id().to_string()) {
            let data = json(scene.map.data());
            self.put(0, self.maps_written.len() as u32, base, &data)?;
        }
        let header = SceneHeader {
            id: scene.id.clone(),
            origin: scene.origin.clone(),
            dt_s: scene.dt_s,
            ego_extent: scene.ego_extent,
            ego_track_id: scene.ego_track_id,
            map_id: scene.map.id().to_string(),
            frames: scene.frames.len(),
        };
        self.put(1, self.scenes as u32, base, &json(&header))?;
        for (index, frame) in scene.frames.iter().enumerate() {
            let rec = FrameRecordRef { scene: &scene.id, index, frame };
            let t = base + (index as f64 * scene.dt_s * 1e9).round() as u64;
            self.put(2, index as u32, t, &json(&rec))?;
        }
        self.scenes += 1;
        Ok(())
    }

    /// Writes the summary and moves the file into place. Returns the number of scenes.
    pub fn finish(mut self) -> Result<u64, SceneError> {
        let mut meta = BTreeMap::new();
        meta.insert("format_version".to_string(), STORE_FORMAT_VERSION.to_string());
        meta.insert("scenes".to_string(), self.scenes.to_string());
        let err = |e: mcap::McapError| corrupt(self.guard.path(), format!("writing MCAP: {e}"));
        self.writer
            .write_metadata(&mcap::records::Metadata { name: "bench.scene_set".into(), metadata: meta })
            .map_err(err)?;
        self.writer.finish().map_err(err)?;
        let inner = self.writer.into_inner();
        let file = inner
            .into_inner()
            .map_err(|e| SceneError::Io { path: self.guard.path().to_path_buf(), source: e.into_error() })?;
        file.sync_all().map_err(io_err(self.guard.path()))?;
        drop(file);
        self.guard.commit().map_err(io_err(&self.path))?;
        Ok(self.scenes)
    }
}

#[derive(Serialize)]
struct FrameRecordRef<'a> {
    scene: &'a str,
    index: usize,
    frame: &'a Frame,
}

/// Serialises a scene record to JSON bytes (the scene types cannot fail to serialise).
fn json<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("scene types serialise to JSON")
}

/// Writes all `scenes` to `path`.
pub fn write_scenes<'a>(path: &Path, scenes: impl IntoIterator<Item = &'a Scene>) -> Result<u64, SceneError> {
    let mut w = SceneWriter::create(path)?;
    for s in scenes {
        w.write(s)?;
    }
    w.finish()
}

/// Largest record (and chunk, decompressed) accepted, bytes: far above what the writer makes,
/// and a bound on what a damaged length field can ask to allocate.
const MAX_RECORD_BYTES: usize = 1 << 30;

/// The messages of an MCAP file in file order, as (topic, data), read with the mcap crate's
/// sans-io reader under [`MAX_RECORD_BYTES`]: its `MessageStream` sizes buffers from the lengths
/// it reads inside chunks with no bound, so a damaged length could ask for any amount of memory
/// (an abort, not an error). Chunk CRCs are checked.
struct Messages<'a> {
    reader: mcap::sans_io::linear_reader::LinearReader,
    buf: &'a [u8],
    topics: HashMap<u16, String>,
}

impl<'a> Messages<'a> {
    fn new(buf: &'a [u8]) -> Self {
        use mcap::sans_io::linear_reader::{LinearReader, LinearReaderOptions};
        let options =
            LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES).with_validate_chunk_crcs(true);
        Messages { reader: LinearReader::new_with_options(options), buf, topics: HashMap::new() }
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<(String, Vec<u8>), mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::records::Record;
        use mcap::sans_io::linear_reader::LinearReadEvent;
        while let Some(event) = self.reader.next_event() {
            let record = match event {
                Err(e) => return Some(Err(e)),
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(self.buf.len());
                    self.reader.insert(len).copy_from_slice(&self.buf[..len]);
                    self.reader.notify_read(len);
                    self.buf = &self.buf[len..];
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => mcap::parse_record(opcode, data),
            };
            match record {
                Err(e) => return Some(Err(e)),
                Ok(Record::Channel(c)) => {
                    self.topics.insert(c.id, c.topic);
                }
                Ok(Record::Message { header, data }) => {
                    return Some(match self.topics.get(&header.channel_id) {
                        Some(topic) => Ok((topic.clone(), data.into_owned())),
                        None => Err(mcap::McapError::UnknownChannel(header.sequence, header.channel_id)),
                    });
                }
                Ok(_) => {}
            }
        }
        None
    }
}

/// Number of scenes in an MCAP scene file, from its summary (cheap: no messages are decoded).
pub fn count_scenes(path: &Path) -> Result<usize, SceneError> {
    let buf = std::fs::read(path).map_err(io_err(path))?;
    let summary = mcap::Summary::read(&buf)
        .map_err(|e| corrupt(path, format!("not a complete MCAP file ({e}); it may be truncated")))?
        .ok_or_else(|| corrupt(path, "MCAP file has no summary section; it may be truncated"))?;
    let scene_channel = summary
        .channels
        .values()
        .find(|c| c.topic == TOPIC_SCENE)
        .ok_or_else(|| corrupt(path, format!("no {TOPIC_SCENE} channel: not a bench scene file")))?;
    let stats = summary.stats.ok_or_else(|| corrupt(path, "MCAP summary has no statistics record"))?;
    Ok(stats.channel_message_counts.get(&scene_channel.id).copied().unwrap_or(0) as usize)
}

/// Reads the scenes of an MCAP scene file in order, handing each to `visit` as soon as it is
/// complete. Errors name the file and the message (scene id, frame index) that is wrong.
pub fn read_scenes(path: &Path, mut visit: impl FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError> {
    let buf = std::fs::read(path).map_err(io_err(path))?;
    if buf.len() < 8 || &buf[..8] != b"\x89MCAP0\r\n" {
        return Err(corrupt(path, "not an MCAP file (bad magic bytes)"));
    }
    let stream = Messages::new(&buf);
    let mut maps: HashMap<String, Arc<Map>> = HashMap::new();
    let mut current: Option<(SceneHeader, Vec<Frame>)> = None;
    let mut done = 0usize;
    let mut finish = |cur: Option<(SceneHeader, Vec<Frame>)>,
                      maps: &HashMap<String, Arc<Map>>,
                      done: &mut usize|
     -> Result<(), SceneError> {
        let Some((h, frames)) = cur else { return Ok(()) };
        if frames.len() != h.frames {
            return Err(corrupt(
                path,
                format!("scene `{}` has {} of its {} frames; the file may be truncated", h.id, frames.len(), h.frames),
            ));
        }
        let map = maps.get(&h.map_id).cloned().ok_or_else(|| {
            corrupt(path, format!("scene `{}` uses map `{}`, which the file does not hold", h.id, h.map_id))
        })?;
        *done += 1;
        visit(Scene {
            id: h.id,
            origin: h.origin,
            dt_s: h.dt_s,
            ego_extent: h.ego_extent,
            ego_track_id: h.ego_track_id,
            map,
            frames,
            columns: Default::default(),
            route: Default::default(),
            paths: Default::default(),
        })
    };
    for (n, msg) in stream.enumerate() {
        let (topic, data) = msg.map_err(|e| {
            let at = current
                .as_ref()
                .map(|(h, f)| format!(" in scene `{}` after frame {}", h.id, f.len()))
                .unwrap_or_default();
            corrupt(path, format!("MCAP message {n}{at}: {e}; the file may be truncated or damaged"))
        })?;
        let what =
            |e: serde_json::Error, rec: &str| corrupt(path, format!("message {n} on {topic}: bad {rec} record: {e}"));
        match topic.as_str() {
            TOPIC_MAP => {
                let map: Map = serde_json::from_slice(&data).map_err(|e| what(e, "map"))?;
                maps.insert(map.id().to_string(), Arc::new(map));
            }
            TOPIC_SCENE => {
                finish(current.take(), &maps, &mut done)?;
                let h: SceneHeader = serde_json::from_slice(&data).map_err(|e| what(e, "scene header"))?;
                // The header's count is checked when the scene ends; it only sizes the buffer
                // here, so a damaged count cannot ask for memory the frames never fill.
                let cap = h.frames.min(1 << 16);
                current = Some((h, Vec::with_capacity(cap)));
            }
            TOPIC_FRAME => {
                let rec: FrameRecord = serde_json::from_slice(&data).map_err(|e| what(e, "frame"))?;
                let Some((h, frames)) = current.as_mut() else {
                    return Err(corrupt(
                        path,
                        format!("message {n}: frame of scene `{}` before any scene header", rec.scene),
                    ));
                };
                if rec.scene != h.id || rec.index != frames.len() {
                    return Err(corrupt(
                        path,
                        format!(
                            "message {n}: expected frame {} of scene `{}`, found frame {} of `{}`",
                            frames.len(),
                            h.id,
                            rec.index,
                            rec.scene
                        ),
                    ));
                }
                frames.push(rec.frame);
            }
            other => {
                return Err(corrupt(path, format!("message {n}: unknown channel `{other}`: not a bench scene file")));
            }
        }
    }
    finish(current.take(), &maps, &mut done)?;
    let count = count_scenes_in(&buf).map_err(|e| corrupt(path, e))?;
    if count != done {
        return Err(corrupt(path, format!("summary lists {count} scenes but {done} were read")));
    }
    Ok(done)
}

fn count_scenes_in(buf: &[u8]) -> Result<usize, String> {
    let summary = mcap::Summary::read(buf)
        .map_err(|e| format!("no valid summary ({e}); the file may be truncated"))?
        .ok_or("MCAP file has no summary section; it may be truncated")?;
    let id = summary.channels.values().find(|c| c.topic == TOPIC_SCENE).map(|c| c.id);
    Ok(match (id, summary.stats) {
        (Some(id), Some(stats)) => stats.channel_message_counts.get(&id).copied().unwrap_or(0) as usize,
        _ => 0,
    })
}

/// Reads every scene of an MCAP scene file.
pub fn read_all(path: &Path) -> Result<Vec<Scene>, SceneError> {
    let mut out = Vec::new();
    read_scenes(path, |s| {
        out.push(s);
        Ok(())
    })?;
    Ok(out)
}
