//! Frames replayed from a recording directory.
//!
//! # Recording layout
//!
//! ```text
//! rec/
//!   index.tsv          # "# omnidrive-frames v1", then one line per frame:
//!                      #  sequence <TAB> timestamp_us <TAB> file name
//!   frame000001.odf    # frame_header (40 bytes) ++ RGB8 payload, same bytes as the socket
//!   ...
//! ```
//!
//! [`RecordingWriter`] produces it; [`ReplayFrameSource`] reads it. The index is read
//! and checked at start-up (sequences strictly increasing, timestamps non-decreasing,
//! files present); each frame file is read into a buffer sized at start-up when its
//! time comes, so replay does not allocate per frame.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use super::{FrameMeta, FrameSource, FrameSourceError, FrameView, admit};
use crate::frame_header::{self, FrameHeader, HEADER_LEN};

/// First line of `index.tsv`.
pub const INDEX_MAGIC: &str = "# omnidrive-frames v1";
/// Index file name inside a recording directory.
pub const INDEX_FILE: &str = "index.tsv";

/// When a recorded frame is released.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplayTiming {
    /// At loop time `now_us >= timestamp_us`: for lockstep replay, where the virtual clock
    /// repeats the recorded times and the output must match bit for bit.
    Absolute,
    /// Shifted so the first frame is released on the first poll (real-time replay).
    Relative,
}

#[derive(Debug, Clone)]
struct Entry {
    sequence: u64,
    timestamp_us: u64,
    path: PathBuf,
}

/// See the module docs.
#[derive(Debug)]
pub struct ReplayFrameSource {
    entries: Vec<Entry>,
    next: usize,
    timing: ReplayTiming,
    t0: Option<u64>,
    buf: Vec<u8>,
    max_width: u16,
    max_height: u16,
    last_sequence: Option<u64>,
}

fn rec_err(path: &Path, what: impl Into<String>) -> FrameSourceError {
    FrameSourceError::Recording {
        path: path.display().to_string(),
        what: what.into(),
    }
}

impl ReplayFrameSource {
    /// Opens and checks `dir/index.tsv`; buffers are sized for `max_width × max_height`.
    pub fn open(
        dir: &Path,
        timing: ReplayTiming,
        max_width: u16,
        max_height: u16,
    ) -> Result<Self, FrameSourceError> {
        let index = dir.join(INDEX_FILE);
        let f =
            File::open(&index).map_err(|e| rec_err(&index, format!("cannot open index: {e}")))?;
        let mut entries: Vec<Entry> = Vec::new();
        for (n, line) in BufReader::new(f).lines().enumerate() {
            let line = line.map_err(|e| rec_err(&index, format!("line {}: {e}", n + 1)))?;
            if n == 0 {
                if line.trim() != INDEX_MAGIC {
                    return Err(rec_err(
                        &index,
                        format!("first line must be {INDEX_MAGIC:?}, found {line:?}"),
                    ));
                }
                continue;
            }
            if line.trim().is_empty() || line.starts_with('#') {
                continue;
            }
            let mut it = line.split('\t');
            let (Some(seq), Some(ts), Some(file), None) =
                (it.next(), it.next(), it.next(), it.next())
            else {
                return Err(rec_err(
                    &index,
                    format!(
                        "line {}: expected sequence<TAB>timestamp_us<TAB>file",
                        n + 1
                    ),
                ));
            };
            let sequence: u64 = seq
                .parse()
                .map_err(|_| rec_err(&index, format!("line {}: bad sequence {seq:?}", n + 1)))?;
            let timestamp_us: u64 = ts
                .parse()
                .map_err(|_| rec_err(&index, format!("line {}: bad timestamp {ts:?}", n + 1)))?;
            if file.contains('/') || file.contains("..") {
                return Err(rec_err(
                    &index,
                    format!(
                        "line {}: file name {file:?} must be inside the recording",
                        n + 1
                    ),
                ));
            }
            if let Some(prev) = entries.last() {
                if sequence <= prev.sequence {
                    return Err(rec_err(
                        &index,
                        format!(
                            "line {}: sequence {sequence} not above {}",
                            n + 1,
                            prev.sequence
                        ),
                    ));
                }
                if timestamp_us < prev.timestamp_us {
                    return Err(rec_err(
                        &index,
                        format!("line {}: timestamp {timestamp_us} goes backwards", n + 1),
                    ));
                }
            }
            let path = dir.join(file);
            if !path.is_file() {
                return Err(rec_err(
                    &path,
                    format!("listed on index line {} but missing", n + 1),
                ));
            }
            entries.push(Entry {
                sequence,
                timestamp_us,
                path,
            });
        }
        Ok(Self {
            entries,
            next: 0,
            timing,
            t0: None,
            buf: vec![0; HEADER_LEN + max_width as usize * max_height as usize * 3],
            max_width,
            max_height,
            last_sequence: None,
        })
    }

    /// Frames in the recording.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the recording has no frames.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Whether every frame has been handed out.
    pub fn finished(&self) -> bool {
        self.next >= self.entries.len()
    }

    fn due(&mut self, now_us: u64) -> Option<usize> {
        let first_ts = self.entries.first()?.timestamp_us;
        let t0 = *self.t0.get_or_insert(now_us);
        let mut newest = None;
        while let Some(e) = self.entries.get(self.next) {
            let release_at = match self.timing {
                ReplayTiming::Absolute => e.timestamp_us,
                ReplayTiming::Relative => t0.saturating_add(e.timestamp_us - first_ts),
            };
            if release_at > now_us {
                break;
            }
            newest = Some(self.next);
            self.next += 1;
        }
        newest
    }
}

impl FrameSource for ReplayFrameSource {
    fn poll(&mut self, now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        let Some(i) = self.due(now_us) else {
            return Ok(None);
        };
        let entry = &self.entries[i];
        let mut f = File::open(&entry.path)?;
        f.read_exact(&mut self.buf[..HEADER_LEN])?;
        let h = frame_header::decode(&self.buf[..HEADER_LEN])?;
        let meta = FrameMeta {
            width: h.width,
            height: h.height,
            sequence: h.sequence,
            timestamp_us: h.timestamp_us,
        };
        admit(&meta, self.max_width, self.max_height, self.last_sequence)?;
        if meta.sequence != entry.sequence || meta.timestamp_us != entry.timestamp_us {
            return Err(rec_err(
                &entry.path,
                format!(
                    "header says sequence {} at {} µs, index says {} at {} µs",
                    meta.sequence, meta.timestamp_us, entry.sequence, entry.timestamp_us
                ),
            ));
        }
        let n = h.payload_len();
        f.read_exact(&mut self.buf[HEADER_LEN..HEADER_LEN + n])?;
        self.last_sequence = Some(meta.sequence);
        Ok(Some(FrameView {
            meta,
            rgb: &self.buf[HEADER_LEN..HEADER_LEN + n],
        }))
    }
}

/// Writes a recording directory that [`ReplayFrameSource`] reads back.
#[derive(Debug)]
pub struct RecordingWriter {
    dir: PathBuf,
    index: File,
    last_sequence: Option<u64>,
}

impl RecordingWriter {
    /// Creates `dir` (and parents) and a fresh index in it.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let mut index = File::create(dir.join(INDEX_FILE))?;
        writeln!(index, "{INDEX_MAGIC}")?;
        Ok(Self {
            dir: dir.to_path_buf(),
            index,
            last_sequence: None,
        })
    }

    /// Appends one RGB8 frame. `rgb.len()` must be `width * height * 3` and sequences
    /// must increase.
    pub fn write(&mut self, header: &FrameHeader, rgb: &[u8]) -> std::io::Result<()> {
        use std::io::{Error, ErrorKind};
        if rgb.len() != header.payload_len() {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "payload {} bytes, header implies {}",
                    rgb.len(),
                    header.payload_len()
                ),
            ));
        }
        if self.last_sequence.is_some_and(|p| header.sequence <= p) {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                "frame sequence must increase",
            ));
        }
        let name = format!("frame{:06}.odf", header.sequence);
        let mut f = File::create(self.dir.join(&name))?;
        f.write_all(&header.encode())?;
        f.write_all(rgb)?;
        writeln!(
            self.index,
            "{}\t{}\t{}",
            header.sequence, header.timestamp_us, name
        )?;
        self.last_sequence = Some(header.sequence);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("omnidrive-fw-rec-{}-{}", tag, std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn writes_and_replays_on_recorded_times() {
        let d = tmpdir("abs");
        let mut w = RecordingWriter::create(&d).unwrap();
        for seq in 1..=3u64 {
            let h = FrameHeader::rgb8(2, 2, seq, seq * 50_000);
            w.write(&h, &[seq as u8; 12]).unwrap();
        }
        drop(w);
        let mut r = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap();
        assert_eq!(r.len(), 3);
        assert!(r.poll(49_999).unwrap().is_none());
        let v = r.poll(50_000).unwrap().unwrap();
        assert_eq!((v.meta.sequence, v.rgb), (1, &[1u8; 12][..]));
        assert!(r.poll(60_000).unwrap().is_none());
        // Two frames due at once: the newest is handed out (a camera drops stale frames).
        let v = r.poll(150_000).unwrap().unwrap();
        assert_eq!((v.meta.sequence, v.rgb[0]), (3, 3));
        assert!(r.finished());
    }

    #[test]
    fn relative_timing_starts_at_first_poll() {
        let d = tmpdir("rel");
        let mut w = RecordingWriter::create(&d).unwrap();
        w.write(&FrameHeader::rgb8(1, 1, 10, 1_000_000), &[1, 2, 3])
            .unwrap();
        w.write(&FrameHeader::rgb8(1, 1, 11, 1_050_000), &[4, 5, 6])
            .unwrap();
        drop(w);
        let mut r = ReplayFrameSource::open(&d, ReplayTiming::Relative, 1, 1).unwrap();
        assert_eq!(r.poll(7).unwrap().unwrap().meta.sequence, 10);
        assert!(r.poll(50_006).unwrap().is_none());
        assert_eq!(r.poll(50_007).unwrap().unwrap().rgb, &[4, 5, 6]);
    }

    #[test]
    fn malformed_recordings_are_refused_with_the_reason() {
        let d = tmpdir("bad");
        std::fs::create_dir_all(&d).unwrap();
        let err = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap_err();
        assert!(err.to_string().contains("cannot open index"), "{err}");
        std::fs::write(d.join(INDEX_FILE), "hello\n").unwrap();
        let err = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap_err();
        assert!(err.to_string().contains("first line"), "{err}");
        std::fs::write(
            d.join(INDEX_FILE),
            format!("{INDEX_MAGIC}\n1\t5\tmissing.odf\n"),
        )
        .unwrap();
        let err = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap_err();
        assert!(err.to_string().contains("missing"), "{err}");
        std::fs::write(d.join("a.odf"), FrameHeader::rgb8(1, 1, 2, 5).encode()).unwrap();
        std::fs::write(
            d.join(INDEX_FILE),
            format!("{INDEX_MAGIC}\n2\t5\ta.odf\n1\t6\ta.odf\n"),
        )
        .unwrap();
        let err = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap_err();
        assert!(err.to_string().contains("not above"), "{err}");
        std::fs::write(
            d.join(INDEX_FILE),
            format!("{INDEX_MAGIC}\n2\t5\t../a.odf\n"),
        )
        .unwrap();
        assert!(ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).is_err());
        // Truncated payload is an error at poll time, not a panic.
        std::fs::write(d.join(INDEX_FILE), format!("{INDEX_MAGIC}\n2\t5\ta.odf\n")).unwrap();
        let mut r = ReplayFrameSource::open(&d, ReplayTiming::Absolute, 4, 4).unwrap();
        assert!(matches!(r.poll(5), Err(FrameSourceError::Io(_))));
    }
}
