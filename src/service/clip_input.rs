//! The frames of a clip job, read from its uploaded parts: at submission to check them (a clip
//! past a limit or undecodable is refused before anything is stored) and in the worker to fit
//! them. Shared so that what was accepted is exactly what runs.
//!
//! A submission is a clip when it has several `file` parts (still images, in order), or one
//! part that is a video (MP4, WebM, MOV: decoded by the ffmpeg program, feature `ffmpeg`) or an
//! animation of more than one frame (GIF, APNG, animated WebP). One still image, a one-frame GIF
//! included, is an image job as before.
//!
//! Limits: a video is written to a temporary file under the data directory for FFmpeg to read
//! (FFmpeg cannot seek in a pipe for MP4/MOV); it is removed when decoding ends. The frames are
//! held decoded (4 bytes a pixel) while they are checked or fitted: `--max-clip-pixels` bounds
//! that.

use crate::engine::clip::frames::{self, ClipInputError, ClipLimits, Frames};
use crate::service::problem::{Code, Problem};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How a clip's frames were given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// One animated GIF, APNG or WebP.
    Animation,
    /// One video file, through FFmpeg.
    Video,
    /// Several still images, one a part.
    Stills,
}

/// What a clip job holds, as stored in its row (`jobs.clip`) and shown in the job resource.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipInfo {
    pub frames: usize,
    /// Frames a second, from the file (an animation's delays, a video's rate) or the
    /// `fps` option; `None` for stills without one.
    pub fps: Option<f64>,
    /// Uploaded `file` parts.
    pub parts: usize,
    pub source: Source,
}

/// The upload format name of a video container (as `input.format`).
pub fn video_format(bytes: &[u8]) -> Option<&'static str> {
    frames::video_container(bytes).map(|k| match k {
        "MOV" => "mov",
        "MP4" => "mp4",
        _ => "webm",
    })
}

/// Whether `files` (the `file` parts) may be a clip: several parts, a video, or an animated
/// format. Decoding says for sure: every GIF counts as animated by its format, and a GIF of one
/// frame is a still image.
pub fn may_be_clip(files: &[impl AsRef<[u8]>]) -> bool {
    match files {
        [] => false,
        [one] => video_format(one.as_ref()).is_some() || frames::is_animated(one.as_ref()),
        _ => true,
    }
}

/// The source of a clip of `parts`.
pub fn source_of(parts: &[impl AsRef<[u8]>]) -> Source {
    match parts {
        [one] if video_format(one.as_ref()).is_some() => Source::Video,
        [_] => Source::Animation,
        _ => Source::Stills,
    }
}

/// Decodes the frames of a clip from its parts (see the module doc). `tmp_dir` receives a
/// video's temporary file.
pub fn decode(
    parts: &[impl AsRef<[u8]>],
    limits: &ClipLimits,
    ffmpeg: Option<&Path>,
    tmp_dir: &Path,
) -> Result<Frames, ClipInputError> {
    match source_of(parts) {
        Source::Stills => {
            if parts.len() > limits.max_frames {
                return Err(ClipInputError::TooManyFrames {
                    max: limits.max_frames,
                });
            }
            // Part k is frame_0000k: the parts carry no names of their own.
            let stills: Vec<(String, &[u8])> = parts
                .iter()
                .enumerate()
                .map(|(i, p)| (frames::frame_name(i), p.as_ref()))
                .collect();
            frames::decode_stills(&stills, limits)
        }
        Source::Animation => frames::decode_animation(parts[0].as_ref(), limits),
        Source::Video => decode_video(parts[0].as_ref(), limits, ffmpeg, tmp_dir),
    }
}

/// A file removed when dropped.
#[cfg(feature = "ffmpeg")]
struct TempFile(std::path::PathBuf);

#[cfg(feature = "ffmpeg")]
impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

#[cfg(feature = "ffmpeg")]
fn decode_video(
    bytes: &[u8],
    limits: &ClipLimits,
    ffmpeg: Option<&Path>,
    tmp_dir: &Path,
) -> Result<Frames, ClipInputError> {
    let io = |e: std::io::Error| ClipInputError::Video(format!("a temporary file: {e}"));
    std::fs::create_dir_all(tmp_dir).map_err(io)?;
    let file = TempFile(tmp_dir.join(format!("{}.video", uuid::Uuid::new_v4())));
    std::fs::write(&file.0, bytes).map_err(io)?;
    let ff = crate::ffmpeg::Ffmpeg::at(ffmpeg);
    crate::ffmpeg::decode_video(&ff, &file.0, limits)
}

#[cfg(not(feature = "ffmpeg"))]
fn decode_video(
    bytes: &[u8],
    _limits: &ClipLimits,
    _ffmpeg: Option<&Path>,
    _tmp_dir: &Path,
) -> Result<Frames, ClipInputError> {
    Err(ClipInputError::VideoNotSupported(
        frames::video_container(bytes).unwrap_or("video"),
        "this build of linesplat has no `ffmpeg` feature; send the frames as images",
    ))
}

/// The problem answering a clip that cannot be taken: 413 past a limit, 415 a video without
/// FFmpeg, 422 undecodable.
pub fn problem(e: &ClipInputError) -> Problem {
    use crate::engine::input::InputError;
    let code = match e {
        ClipInputError::TooManyFrames { .. }
        | ClipInputError::TooManyPixels { .. }
        | ClipInputError::TooLong { .. }
        | ClipInputError::Frame(InputError::TooLarge { .. })
        | ClipInputError::InFrame {
            error: InputError::TooLarge { .. },
            ..
        } => Code::ClipTooLarge,
        ClipInputError::VideoNotSupported(..) | ClipInputError::FfmpegMissing(_) => {
            Code::UnsupportedImageFormat
        }
        _ => Code::ClipUndecodable,
    };
    Problem::new(code, format!("the clip: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_that_may_be_clips_and_what_decoding_says() {
        let one = frames::tests::gif(1, 16, 16);
        let three = frames::tests::gif(3, 16, 16);
        let limits = ClipLimits::default();
        let frames_of = |p: &[u8]| {
            decode(&[p], &limits, None, Path::new("/x"))
                .unwrap()
                .images
                .len()
        };
        // A GIF may be a clip; decoding tells one frame (an image job) from three.
        assert!(may_be_clip(&[&one]) && may_be_clip(&[&three]));
        assert_eq!((frames_of(&one), frames_of(&three)), (1, 3));
        let mut png = Vec::new();
        image::DynamicImage::new_luma8(8, 8)
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        assert!(!may_be_clip(&[&png]) && !may_be_clip(&[] as &[&[u8]]));
        assert!(may_be_clip(&[&png, &png]));
        assert_eq!(source_of(&[&three]), Source::Animation);
        assert_eq!(source_of(&[&png, &png]), Source::Stills);
        let mut mp4 = vec![0, 0, 0, 24];
        mp4.extend_from_slice(b"ftypisom\0\0\0\0");
        assert!(may_be_clip(&[&mp4]));
        assert_eq!(video_format(&mp4), Some("mp4"));
        assert_eq!(source_of(&[&mp4]), Source::Video);
    }

    #[test]
    fn limits_are_413_and_bad_frames_422() {
        let limits = ClipLimits {
            max_frames: 2,
            ..ClipLimits::default()
        };
        let three = frames::tests::gif(3, 16, 16);
        let e = decode(&[&three], &limits, None, Path::new("/nonexistent")).unwrap_err();
        assert_eq!(
            problem(&e).code.status(),
            axum::http::StatusCode::PAYLOAD_TOO_LARGE
        );
        let e = decode(
            &[&b"not an image"[..], &b"x"[..]],
            &limits,
            None,
            Path::new("/x"),
        )
        .unwrap_err();
        let p = problem(&e);
        assert_eq!(
            p.code.status(),
            axum::http::StatusCode::UNPROCESSABLE_ENTITY
        );
        assert!(p.detail.contains("frame_00000"), "{}", p.detail);
    }
}
