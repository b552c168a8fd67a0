//! The frames of a clip: an animated GIF, APNG or WebP, or a list of still images (a folder of
//! frames, read by the caller), decoded to grey with the clip's limits checked as frames
//! arrive, so a clip past a limit is refused before the rest of it is decoded.
//!
//! Limits: the frame rate of an animated file is taken from its frame delays (their median);
//! a list of stills has none (the caller says it, `--fps`). Video containers (MP4, WebM, MOV)
//! are recognised here but decoded by the FFmpeg program (`crate::ffmpeg`, feature `ffmpeg`):
//! [`decode_animation`] refuses them with an error saying so.

use crate::engine::input::{decode_image, InputError, InputLimits};
use crate::engine::render::GrayImage;
use image::{AnimationDecoder, ImageDecoder};
use std::io::Cursor;
use std::time::Duration;

/// Limits of one clip, on top of each frame's [`InputLimits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipLimits {
    pub frame: InputLimits,
    /// Most frames.
    pub max_frames: usize,
    /// Most pixels over all frames (width × height × frames).
    pub max_total_pixels: u64,
    /// Longest clip (by its frame delays).
    pub max_duration: Duration,
}

impl Default for ClipLimits {
    /// 600 frames, 600 megapixels in all, 10 minutes.
    fn default() -> Self {
        ClipLimits {
            frame: InputLimits::default(),
            max_frames: 600,
            max_total_pixels: 600 * 1024 * 1024,
            max_duration: Duration::from_secs(600),
        }
    }
}

/// Decoded frames: names (`frame_00000`... for an animated file), images of one size, and
/// the frame rate where the input has one.
#[derive(Clone, Debug)]
pub struct Frames {
    pub names: Vec<String>,
    pub images: Vec<GrayImage>,
    pub fps: Option<f64>,
}

/// Why a clip was refused.
#[derive(Debug, thiserror::Error)]
pub enum ClipInputError {
    #[error("{0}")]
    Frame(#[from] InputError),
    #[error("frame {name}: {error}")]
    InFrame { name: String, error: InputError },
    #[error("the clip has no frames")]
    NoFrames,
    #[error("the clip has more than {max} frames (the limit)")]
    TooManyFrames { max: usize },
    #[error("the clip has more than {max} pixels over all its frames (the limit)")]
    TooManyPixels { max: u64 },
    #[error("the clip is longer than {max:?} (the limit)")]
    TooLong { max: Duration },
    #[error(
        "frame {name} is {w}x{h} but the first frame is {w0}x{h0}: every frame must have one size"
    )]
    MixedSizes {
        name: String,
        w: u32,
        h: u32,
        w0: u32,
        h0: u32,
    },
    #[error("this is a {0} video: decoding video files needs FFmpeg (the `ffmpeg` feature of linesplat and the ffmpeg program); {1}")]
    VideoNotSupported(&'static str, &'static str),
    #[error("{0}")]
    Video(String),
    /// The ffmpeg (or ffprobe) program is not there: what to install or configure.
    #[error("{0}")]
    FfmpegMissing(String),
    #[error("cannot decode the animation: {0}")]
    Decode(String),
}

/// Checks a clip's canvas of `w × h` against the frame limits, before any frame is decoded.
pub fn check_canvas(w: u32, h: u32, limits: &ClipLimits) -> Result<(), ClipInputError> {
    if w == 0 || h == 0 {
        return Err(InputError::Empty {
            width: w,
            height: h,
        }
        .into());
    }
    if !limits.frame.allows(w, h) {
        return Err(InputError::TooLarge {
            width: w,
            height: h,
            max_side: limits.frame.max_side,
            max_pixels: limits.frame.max_pixels,
        }
        .into());
    }
    Ok(())
}

/// Name of the `i`-th frame of an animated file.
pub fn frame_name(i: usize) -> String {
    format!("frame_{i:05}")
}

/// The container of a video file, recognised from its first bytes.
pub fn video_container(bytes: &[u8]) -> Option<&'static str> {
    if bytes.len() >= 12 && &bytes[4..8] == b"ftyp" {
        return Some(if &bytes[8..10] == b"qt" { "MOV" } else { "MP4" });
    }
    if bytes.starts_with(&[0x1a, 0x45, 0xdf, 0xa3]) {
        return Some("WebM/Matroska");
    }
    None
}

/// Frames as they are decoded, checking the clip's limits at each (the decoders here and the
/// FFmpeg one, `crate::ffmpeg`, share it).
pub struct Collector<'a> {
    limits: &'a ClipLimits,
    frames: Frames,
    pixels: u64,
    duration: Duration,
    delays: Vec<f64>,
}

impl<'a> Collector<'a> {
    pub fn new(limits: &'a ClipLimits) -> Self {
        Collector {
            limits,
            frames: Frames {
                names: Vec::new(),
                images: Vec::new(),
                fps: None,
            },
            pixels: 0,
            duration: Duration::ZERO,
            delays: Vec::new(),
        }
    }

    /// Checks a frame of `w × h` before it is decoded.
    pub fn admit(&mut self, name: &str, w: u32, h: u32) -> Result<(), ClipInputError> {
        if self.frames.images.len() >= self.limits.max_frames {
            return Err(ClipInputError::TooManyFrames {
                max: self.limits.max_frames,
            });
        }
        if let Some(first) = self.frames.images.first() {
            if (first.width, first.height) != (w, h) {
                return Err(ClipInputError::MixedSizes {
                    name: name.to_string(),
                    w,
                    h,
                    w0: first.width,
                    h0: first.height,
                });
            }
        }
        self.pixels = self.pixels.saturating_add(u64::from(w) * u64::from(h));
        if self.pixels > self.limits.max_total_pixels {
            return Err(ClipInputError::TooManyPixels {
                max: self.limits.max_total_pixels,
            });
        }
        Ok(())
    }

    /// Frames so far.
    pub fn len(&self) -> usize {
        self.frames.images.len()
    }

    /// Whether no frame came yet.
    pub fn is_empty(&self) -> bool {
        self.frames.images.is_empty()
    }

    /// Adds a frame [`Collector::admit`] let in.
    pub fn push(&mut self, name: String, img: GrayImage) {
        self.frames.names.push(name);
        self.frames.images.push(img);
    }

    /// Adds a frame's display time, checking the clip's length.
    pub fn delay(&mut self, d: Duration) -> Result<(), ClipInputError> {
        self.duration += d;
        if self.duration > self.limits.max_duration {
            return Err(ClipInputError::TooLong {
                max: self.limits.max_duration,
            });
        }
        self.delays.push(d.as_secs_f64());
        Ok(())
    }

    /// The frames, with the rate from their delays' median; an error for none.
    pub fn finish(mut self) -> Result<Frames, ClipInputError> {
        if self.frames.images.is_empty() {
            return Err(ClipInputError::NoFrames);
        }
        let mut d: Vec<f64> = self.delays.iter().copied().filter(|d| *d > 0.0).collect();
        d.sort_by(f64::total_cmp);
        if let Some(m) = d.get(d.len() / 2) {
            self.frames.fps = Some(1.0 / m);
        }
        Ok(self.frames)
    }
}

/// Still images in order, each `(name, bytes)`: every one decodes, and all have one size.
pub fn decode_stills(
    stills: &[(String, impl AsRef<[u8]>)],
    limits: &ClipLimits,
) -> Result<Frames, ClipInputError> {
    let mut c = Collector::new(limits);
    for (name, bytes) in stills {
        let img = decode_image(bytes.as_ref(), &limits.frame).map_err(|error| {
            ClipInputError::InFrame {
                name: name.clone(),
                error,
            }
        })?;
        c.admit(name, img.width, img.height)?;
        c.push(name.clone(), img);
    }
    c.finish()
}

/// Whether `bytes` hold an animation of more than one frame (GIF, APNG, WebP).
pub fn is_animated(bytes: &[u8]) -> bool {
    match image::guess_format(bytes) {
        Ok(image::ImageFormat::Gif) => true,
        Ok(image::ImageFormat::Png) => image::codecs::png::PngDecoder::new(Cursor::new(bytes))
            .and_then(|d| d.is_apng())
            .unwrap_or(false),
        Ok(image::ImageFormat::WebP) => image::codecs::webp::WebPDecoder::new(Cursor::new(bytes))
            .map(|d| d.has_animation())
            .unwrap_or(false),
        _ => false,
    }
}

/// One animated file (GIF, APNG or animated WebP), or a video file (refused, see the module
/// doc). A still image gives a clip of one frame.
pub fn decode_animation(bytes: &[u8], limits: &ClipLimits) -> Result<Frames, ClipInputError> {
    if let Some(kind) = video_container(bytes) {
        return Err(ClipInputError::VideoNotSupported(
            kind,
            "this call decodes images only; give the frames as images (a folder, or an animated GIF, APNG or WebP)",
        ));
    }
    let dec = |e: image::ImageError| ClipInputError::Decode(e.to_string());
    let animated = match image::guess_format(bytes) {
        Ok(image::ImageFormat::Gif) => true,
        Ok(image::ImageFormat::Png | image::ImageFormat::WebP) => is_animated(bytes),
        _ => false,
    };
    if !animated {
        return decode_stills(&[(frame_name(0), bytes.to_vec())], limits);
    }
    // The canvas size, checked before any frame is decoded.
    let (w, h) = image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| ClipInputError::Decode(e.to_string()))?
        .into_dimensions()
        .map_err(dec)?;
    check_canvas(w, h, limits)?;
    // And the decoder held to it: a frame inside may claim a larger size than the canvas.
    let mut lim = image::Limits::default();
    lim.max_image_width = Some(w);
    lim.max_image_height = Some(h);
    lim.max_alloc = Some(u64::from(w) * u64::from(h) * 64);
    let frames: image::Frames = match image::guess_format(bytes) {
        Ok(image::ImageFormat::Gif) => {
            let mut d = image::codecs::gif::GifDecoder::new(Cursor::new(bytes)).map_err(dec)?;
            d.set_limits(lim).map_err(dec)?;
            d.into_frames()
        }
        Ok(image::ImageFormat::Png) => {
            let mut d = image::codecs::png::PngDecoder::new(Cursor::new(bytes)).map_err(dec)?;
            d.set_limits(lim).map_err(dec)?;
            d.apng().map_err(dec)?.into_frames()
        }
        _ => {
            let mut d = image::codecs::webp::WebPDecoder::new(Cursor::new(bytes)).map_err(dec)?;
            d.set_limits(lim).map_err(dec)?;
            d.into_frames()
        }
    };
    let mut c = Collector::new(limits);
    for (i, f) in frames.enumerate() {
        let name = frame_name(i);
        c.admit(&name, w, h)?;
        let f = f.map_err(dec)?;
        c.delay(Duration::from(f.delay()))?;
        let buf = f.into_buffer();
        if buf.dimensions() != (w, h) {
            return Err(ClipInputError::MixedSizes {
                name,
                w: buf.width(),
                h: buf.height(),
                w0: w,
                h0: h,
            });
        }
        c.push(
            name,
            GrayImage::from_dynamic(&image::DynamicImage::ImageRgba8(buf)),
        );
    }
    c.finish()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use image::codecs::gif::{GifEncoder, Repeat};
    use image::{Delay, Frame, Rgba, RgbaImage};

    /// A GIF of `n` frames of `w × h`, a black dot moving right, 10 frames a second.
    pub fn gif(n: usize, w: u32, h: u32) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut e = GifEncoder::new(&mut out);
            e.set_repeat(Repeat::Infinite).unwrap();
            for i in 0..n {
                let mut img = RgbaImage::from_pixel(w, h, Rgba([255, 255, 255, 255]));
                img.put_pixel(i as u32 % w, h / 2, Rgba([0, 0, 0, 255]));
                let f = Frame::from_parts(img, 0, 0, Delay::from_numer_denom_ms(100, 1));
                e.encode_frame(f).unwrap();
            }
        }
        out
    }

    #[test]
    fn an_animated_gif_gives_its_frames_in_order_and_its_rate() {
        let f = decode_animation(&gif(4, 16, 8), &ClipLimits::default()).unwrap();
        assert_eq!(
            f.names,
            ["frame_00000", "frame_00001", "frame_00002", "frame_00003"]
        );
        assert_eq!(f.images.len(), 4);
        for (i, img) in f.images.iter().enumerate() {
            assert!(img.get(i as u32, 4) < 0.1, "frame {i} has its dot");
            assert!(img.get((i as u32 + 1) % 16, 4) > 0.9);
        }
        assert!((f.fps.unwrap() - 10.0).abs() < 1e-6, "{:?}", f.fps);
    }

    #[test]
    fn limits_are_checked_as_frames_arrive() {
        let lim = ClipLimits {
            max_frames: 3,
            ..ClipLimits::default()
        };
        let e = decode_animation(&gif(5, 16, 8), &lim).unwrap_err();
        assert!(matches!(e, ClipInputError::TooManyFrames { max: 3 }), "{e}");
        let lim = ClipLimits {
            max_total_pixels: 16 * 8 * 2,
            ..ClipLimits::default()
        };
        let e = decode_animation(&gif(5, 16, 8), &lim).unwrap_err();
        assert!(matches!(e, ClipInputError::TooManyPixels { .. }), "{e}");
        let lim = ClipLimits {
            max_duration: Duration::from_millis(250),
            ..ClipLimits::default()
        };
        let e = decode_animation(&gif(5, 16, 8), &lim).unwrap_err();
        assert!(matches!(e, ClipInputError::TooLong { .. }), "{e}");
    }

    fn png(w: u32, h: u32) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        image::DynamicImage::ImageRgba8(RgbaImage::from_pixel(w, h, Rgba([255, 255, 255, 255])))
            .write_to(&mut out, image::ImageFormat::Png)
            .unwrap();
        out.into_inner()
    }

    #[test]
    fn stills_must_share_one_size_and_each_decode() {
        let ok = decode_stills(
            &[("a".into(), png(8, 8)), ("b".into(), png(8, 8))],
            &ClipLimits::default(),
        )
        .unwrap();
        assert_eq!(ok.names, ["a", "b"]);
        assert_eq!(ok.fps, None);
        let e = decode_stills(
            &[("a".into(), png(8, 8)), ("b".into(), png(9, 8))],
            &ClipLimits::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("frame b is 9x8"), "{e}");
        let e = decode_stills(
            &[("a".into(), png(8, 8)), ("b".into(), b"junk".to_vec())],
            &ClipLimits::default(),
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("frame b:"), "{e}");
        let none: &[(String, Vec<u8>)] = &[];
        let e = decode_stills(none, &ClipLimits::default()).unwrap_err();
        assert!(matches!(e, ClipInputError::NoFrames));
    }

    #[test]
    fn video_files_and_truncated_animations_are_clear_errors() {
        let mut mp4 = vec![0, 0, 0, 24];
        mp4.extend_from_slice(b"ftypisom\0\0\0\0");
        let e = decode_animation(&mp4, &ClipLimits::default()).unwrap_err();
        assert!(e.to_string().contains("needs FFmpeg"), "{e}");
        let g = gif(4, 16, 8);
        let e = decode_animation(&g[..g.len() / 2], &ClipLimits::default());
        assert!(e.is_err(), "a truncated GIF is an error, not a short clip");
    }
}
