//! Video files (MP4, WebM, MOV, anything FFmpeg reads) decoded by the `ffmpeg` program through a
//! pipe (feature `ffmpeg`): `ffprobe` reads the stream's size, rate, frame count and duration,
//! which are checked against the clip's limits before a frame is decoded; `ffmpeg` then writes
//! grey raw frames to its stdout, and each is checked again as it arrives (a container may not
//! say its frame count), the decoder killed at the first frame past a limit.
//!
//! Why the program and not a binding (ffmpeg-next): a binding builds against one version of
//! the libav* headers and links them into every build, the service's included; the program is
//! found at run time (`--ffmpeg PATH`, `LINESPLAT_FFMPEG`, or `ffmpeg` on PATH, with `ffprobe`
//! beside it), so a build without FFmpeg installed still works and says what is missing when a
//! video arrives.
//!
//! Limits: the first video stream only; frames are taken as the decoder outputs them (no
//! frame-rate conversion), converted to grey by FFmpeg (`-pix_fmt gray`, BT.601 luma); the rate
//! is the stream's average frame rate.

use crate::engine::clip::frames::{
    check_canvas, frame_name, ClipInputError, ClipLimits, Collector, Frames,
};
use crate::engine::render::GrayImage;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Where the programs are.
#[derive(Clone, Debug)]
pub struct Ffmpeg {
    pub ffmpeg: PathBuf,
    pub ffprobe: PathBuf,
}

impl Ffmpeg {
    /// `ffmpeg` at `path` (default: `ffmpeg` on PATH), and `ffprobe` beside it.
    pub fn at(path: Option<&Path>) -> Self {
        let ffmpeg = path.map_or_else(|| PathBuf::from("ffmpeg"), Path::to_path_buf);
        let ffprobe = match ffmpeg.parent() {
            Some(dir) if !dir.as_os_str().is_empty() => dir.join("ffprobe"),
            _ => PathBuf::from("ffprobe"),
        };
        Ffmpeg { ffmpeg, ffprobe }
    }

    fn run_error(program: &Path, e: std::io::Error) -> ClipInputError {
        if e.kind() == std::io::ErrorKind::NotFound {
            ClipInputError::FfmpegMissing(format!(
                "decoding video files needs FFmpeg, and {} was not found: install FFmpeg (Debian: \
                 apt-get install ffmpeg) or say where it is with --ffmpeg PATH / LINESPLAT_FFMPEG, \
                 or give the frames as images",
                program.display()
            ))
        } else {
            ClipInputError::Video(format!("running {}: {e}", program.display()))
        }
    }
}

/// What ffprobe says of the first video stream.
#[derive(Debug, PartialEq)]
struct Probe {
    width: u32,
    height: u32,
    fps: Option<f64>,
    frames: Option<u64>,
    duration: Option<f64>,
}

fn rate(s: &str) -> Option<f64> {
    let (n, d) = s.split_once('/')?;
    let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
    (n > 0.0 && d > 0.0).then_some(n / d)
}

fn probe(ff: &Ffmpeg, path: &Path) -> Result<Probe, ClipInputError> {
    let out = Command::new(&ff.ffprobe)
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg("stream=width,height,avg_frame_rate,nb_frames,duration:format=duration")
        .args(["-of", "json"])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| Ffmpeg::run_error(&ff.ffprobe, e))?;
    if !out.status.success() {
        return Err(ClipInputError::Video(format!(
            "not a video FFmpeg can read: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| ClipInputError::Video(format!("ffprobe's answer: {e}")))?;
    let s = &v["streams"][0];
    let (Some(width), Some(height)) = (s["width"].as_u64(), s["height"].as_u64()) else {
        return Err(ClipInputError::Video("the file has no video stream".into()));
    };
    let num = |x: &serde_json::Value| x.as_str().and_then(|t| t.parse::<f64>().ok());
    Ok(Probe {
        width: u32::try_from(width).unwrap_or(u32::MAX),
        height: u32::try_from(height).unwrap_or(u32::MAX),
        fps: s["avg_frame_rate"].as_str().and_then(rate),
        frames: s["nb_frames"].as_str().and_then(|t| t.parse().ok()),
        duration: num(&s["duration"]).or_else(|| num(&v["format"]["duration"])),
    })
}

/// Decodes the video file at `path` into grey frames (`frame_00000`...), with `limits`.
pub fn decode_video(
    ff: &Ffmpeg,
    path: &Path,
    limits: &ClipLimits,
) -> Result<Frames, ClipInputError> {
    let p = probe(ff, path)?;
    let (w, h) = (p.width, p.height);
    check_canvas(w, h, limits)?;
    // What the container says, checked before anything is decoded.
    if let Some(n) = p.frames {
        if n > limits.max_frames as u64 {
            return Err(ClipInputError::TooManyFrames {
                max: limits.max_frames,
            });
        }
        if n.saturating_mul(u64::from(w) * u64::from(h)) > limits.max_total_pixels {
            return Err(ClipInputError::TooManyPixels {
                max: limits.max_total_pixels,
            });
        }
    }
    if p.duration
        .is_some_and(|d| d > limits.max_duration.as_secs_f64())
    {
        return Err(ClipInputError::TooLong {
            max: limits.max_duration,
        });
    }
    let mut child = Command::new(&ff.ffmpeg)
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args([
            "-map",
            "0:v:0",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "gray",
            "-fps_mode",
            "passthrough",
            "-",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Ffmpeg::run_error(&ff.ffmpeg, e))?;
    let mut stdout = child.stdout.take().expect("piped stdout");
    let mut stderr = child.stderr.take().expect("piped stderr");
    // Drain stderr alongside, so a chatty decoder never blocks on a full pipe.
    let errors = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let frame_bytes = w as usize * h as usize;
    let mut c = Collector::new(limits);
    let step = p.fps.map(|f| Duration::from_secs_f64(1.0 / f));
    let mut buf = vec![0u8; frame_bytes];
    let result = loop {
        let i = c.len();
        match read_full(&mut stdout, &mut buf) {
            Ok(0) => break Ok(()),
            Ok(n) if n < frame_bytes => {
                break Err(ClipInputError::Video(format!(
                    "frame {i} ended after {n} of {frame_bytes} bytes"
                )))
            }
            Ok(_) => {}
            Err(e) => {
                break Err(ClipInputError::Video(format!(
                    "reading ffmpeg's output: {e}"
                )))
            }
        }
        let name = frame_name(i);
        if let Err(e) = c.admit(&name, w, h) {
            break Err(e);
        }
        if let Some(d) = step {
            if let Err(e) = c.delay(d) {
                break Err(e);
            }
        }
        let data = buf.iter().map(|&v| f32::from(v) / 255.0).collect();
        c.push(
            name,
            GrayImage {
                width: w,
                height: h,
                data,
            },
        );
    };
    if result.is_err() {
        let _ = child.kill();
    }
    drop(stdout);
    let status = child.wait();
    let log = errors.join().unwrap_or_default();
    result?;
    match status {
        Ok(s) if s.success() => {}
        Ok(s) => {
            return Err(ClipInputError::Video(format!(
                "ffmpeg could not decode it ({s}): {}",
                log.trim()
            )))
        }
        Err(e) => return Err(ClipInputError::Video(format!("waiting for ffmpeg: {e}"))),
    }
    let mut frames = c.finish()?;
    frames.fps = p.fps;
    Ok(frames)
}

/// Reads until `buf` is full or the stream ends; the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_program_paths() {
        assert_eq!(
            rate("24000/1001").map(|r| (r * 1000.0).round()),
            Some(23976.0)
        );
        assert_eq!(rate("0/0"), None);
        let f = Ffmpeg::at(Some(Path::new("/opt/ff/bin/ffmpeg")));
        assert_eq!(f.ffprobe, Path::new("/opt/ff/bin/ffprobe"));
        assert_eq!(Ffmpeg::at(None).ffprobe, Path::new("ffprobe"));
    }

    #[test]
    fn a_missing_program_says_what_is_missing() {
        let ff = Ffmpeg::at(Some(Path::new("/nonexistent/ffmpeg")));
        let e = decode_video(&ff, Path::new("x.mp4"), &ClipLimits::default()).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("needs FFmpeg") && m.contains("/nonexistent/ffprobe"),
            "{m}"
        );
    }
}
