//! `linesplat video INPUT... -o CLIP.json`: a clip of line-art frames to one set of strokes with
//! stable ids that moves through it ([`linesplat::engine::clip`]), written as a
//! `linesplat-clip` v1 JSON, per-frame drawings (`--frames DIR`: `STEM.json` and `STEM.svg`) and
//! an animated SVG (`--svg`).
//!
//! INPUT is a folder of frames (images sorted by name), several image files in the order
//! given, one animated GIF, APNG or WebP, or one video file (MP4, WebM, MOV, ...), decoded by the
//! ffmpeg program ([`linesplat::ffmpeg`], feature `ffmpeg`).
//!
//! `--init CLIP.json` fits an edited clip to the frames again (with `--freeze-stroke ID` holding
//! strokes in every frame).
//!
//! Limits: see the clip modules: frames are fitted one after another (no joint fit).

use super::output::{check_output, input_error, write_file, Failure};
use linesplat::engine::clip::frames::{self, ClipLimits, Frames};
use linesplat::engine::clip::sequence::{self, ClipOptions, ClipProgress, Tracker};
use linesplat::engine::clip::{format, svg};
use linesplat::engine::export;
use linesplat::engine::input::InputLimits;
use linesplat::engine::pipeline::{GroupFreeze, VectorizeOptions};
use linesplat::engine::render::backend::{self, BackendChoice};
use linesplat::engine::splat::budget::MAX_CANVAS_PIXELS;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Image file extensions read from a folder of frames.
const FRAME_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "webp", "bmp", "tif", "tiff", "gif"];

/// The flags of `linesplat video`.
#[derive(clap::Args)]
pub struct VideoCmd {
    /// A folder of frames, several image files in order, or one animated GIF, APNG or WebP.
    #[arg(required = true)]
    input: Vec<PathBuf>,
    /// Where to write the clip (linesplat-clip JSON v1).
    #[arg(short, long)]
    output: PathBuf,
    /// Also write each frame as DIR/STEM.json and DIR/STEM.svg (strokes hidden in a frame are
    /// left out of it; ids are the clip's).
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Also write an animated SVG (SMIL) of the clip.
    #[arg(long, value_name = "ANIMATED.svg")]
    svg: Option<PathBuf>,
    /// Frame rate (default: the animated file's own, else 12).
    #[arg(long)]
    fps: Option<f64>,
    /// Iteration cap of each tracked frame's fit (default 80; 0: carried only). Keyframes use
    /// the mode's schedule.
    #[arg(long)]
    iterations: Option<u32>,
    /// Stop fitting after this many seconds; later frames are carried by the tracker alone.
    #[arg(long = "time-limit", value_name = "SECONDS")]
    time_limit: Option<f64>,
    /// How strokes move to the next frame before its fit: `geometric` (matched to its ink) or
    /// `unmoved` (the last frame's strokes as they are; for comparison).
    #[arg(long, default_value = "geometric")]
    tracker: Tracker,
    /// Fit this clip (linesplat-clip JSON, possibly edited) to the frames again instead of
    /// starting afresh: strokes keep their ids, base positions and visibilities.
    #[arg(long, value_name = "CLIP.json")]
    init: Option<PathBuf>,
    /// With --init: parameter groups to hold fixed for every stroke (points; widths and
    /// textures are always held in a clip's frames).
    #[arg(long, default_value = "")]
    freeze: GroupFreeze,
    /// With --init: ids of strokes to hold entirely fixed in every frame; repeatable.
    #[arg(long = "freeze-stroke", value_name = "ID")]
    freeze_stroke: Vec<u64>,
    /// Most frames accepted.
    #[arg(long, default_value_t = ClipLimits::default().max_frames)]
    max_frames: usize,
    /// Largest frame, in pixels (width × height).
    #[arg(long, default_value_t = InputLimits::default().max_pixels,
          value_parser = clap::value_parser!(u64).range(1..=MAX_CANVAS_PIXELS))]
    max_pixels: u64,
    /// The ffmpeg program that decodes video files (ffprobe is looked for beside it); default:
    /// `ffmpeg` on PATH.
    #[arg(long, env = "LINESPLAT_FFMPEG", value_name = "PATH")]
    ffmpeg: Option<PathBuf>,
    /// Renderer: `auto`, `gpu` or `cpu`.
    #[arg(long, default_value = "auto")]
    backend: BackendChoice,
    /// Print nothing but errors.
    #[arg(long)]
    quiet: bool,
}

/// The frames named on the command line.
fn read_frames(
    inputs: &[PathBuf],
    limits: &ClipLimits,
    ffmpeg: Option<&Path>,
) -> Result<Frames, Failure> {
    let first = &inputs[0];
    if inputs.len() == 1 && first.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(first)
            .map_err(|e| input_error(first, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_file()
                    && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        FRAME_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str())
                    })
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(input_error(
                first,
                format!("the folder has no images ({})", FRAME_EXTENSIONS.join(", ")),
            ));
        }
        return stills(&files, limits, first);
    }
    if inputs.len() == 1 {
        if let Some(kind) = video_kind(first)? {
            return decode_video(first, kind, limits, ffmpeg);
        }
        let bytes = std::fs::read(first).map_err(|e| input_error(first, e))?;
        return frames::decode_animation(&bytes, limits).map_err(|e| input_error(first, e));
    }
    stills(inputs, limits, first)
}

/// Extensions read as video files whatever their first bytes say.
const VIDEO_EXTENSIONS: &[&str] = &["mp4", "m4v", "mov", "webm", "mkv", "avi"];

/// The container of a video file (from its first bytes, or its extension), `None` for images.
fn video_kind(path: &Path) -> Result<Option<&'static str>, Failure> {
    let mut head = [0u8; 16];
    let mut f = std::fs::File::open(path).map_err(|e| input_error(path, e))?;
    let n = std::io::Read::read(&mut f, &mut head).map_err(|e| input_error(path, e))?;
    if let Some(k) = frames::video_container(&head[..n]) {
        return Ok(Some(k));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    Ok(ext
        .filter(|e| VIDEO_EXTENSIONS.contains(&e.as_str()))
        .map(|_| "video"))
}

#[cfg(feature = "ffmpeg")]
fn decode_video(
    path: &Path,
    _kind: &str,
    limits: &ClipLimits,
    ffmpeg: Option<&Path>,
) -> Result<Frames, Failure> {
    let ff = linesplat::ffmpeg::Ffmpeg::at(ffmpeg);
    linesplat::ffmpeg::decode_video(&ff, path, limits).map_err(|e| input_error(path, e))
}

#[cfg(not(feature = "ffmpeg"))]
fn decode_video(
    path: &Path,
    kind: &'static str,
    _limits: &ClipLimits,
    _ffmpeg: Option<&Path>,
) -> Result<Frames, Failure> {
    Err(input_error(
        path,
        frames::ClipInputError::VideoNotSupported(
            kind,
            "this build of linesplat has no `ffmpeg` feature; rebuild with it, or give the frames as images",
        ),
    ))
}

fn stills(files: &[PathBuf], limits: &ClipLimits, shown: &Path) -> Result<Frames, Failure> {
    if files.len() > limits.max_frames {
        return Err(input_error(
            shown,
            format!(
                "{} frames, more than the limit of {} (--max-frames)",
                files.len(),
                limits.max_frames
            ),
        ));
    }
    let mut read = Vec::with_capacity(files.len());
    for f in files {
        let bytes = std::fs::read(f).map_err(|e| input_error(f, e))?;
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        read.push((stem, bytes));
    }
    frames::decode_stills(&read, limits).map_err(|e| match &e {
        // Name the frame's own file.
        frames::ClipInputError::InFrame { name, error } => {
            let file = files
                .iter()
                .find(|f| f.file_stem().is_some_and(|s| s.to_string_lossy() == *name))
                .map_or(shown, |f| f.as_path());
            input_error(file, error)
        }
        _ => input_error(shown, e),
    })
}

/// Progress on a terminal: a bar over the frames (stage, keyframes, worst PSNR).
fn progress_bar(enabled: bool) -> impl FnMut(&ClipProgress) -> ControlFlow<()> {
    let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>8} [{bar:30}] frame {pos}/{len} {msg} ({elapsed})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    });
    move |p: &ClipProgress| {
        if let Some(b) = &bar {
            b.set_length(p.frames as u64);
            b.set_prefix(p.stage);
            b.set_position(p.frame as u64 + 1);
            b.set_message(format!(
                "{} keyframes, {} strokes, worst {:.2} dB",
                p.keyframes, p.strokes, p.worst_psnr
            ));
        }
        ControlFlow::Continue(())
    }
}

/// Runs `linesplat video`.
pub fn run(cmd: &VideoCmd) -> Result<(), Failure> {
    let start = std::time::Instant::now();
    for p in [Some(&cmd.output), cmd.svg.as_ref()].into_iter().flatten() {
        check_output(p)?;
        if let Some(i) = cmd.init.as_ref().filter(|i| super::output::same_file(i, p)) {
            return Err(input_error(
                p,
                format!(
                    "is also --init {}; give the output its own file",
                    i.display()
                ),
            ));
        }
    }
    if let Some(dir) = &cmd.frames {
        if !dir.is_dir() {
            return Err(input_error(dir, "is not a folder (--frames needs one)"));
        }
    }
    if let Some(fps) = cmd.fps {
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(Failure {
                code: 2,
                message: format!("--fps {fps}: expected a rate in (0, 1000]"),
            });
        }
    }
    let time_limit = match cmd.time_limit {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            return Err(Failure {
                code: 2,
                message: format!("--time-limit {s}: expected seconds above 0"),
            })
        }
        Some(s) => Some(Duration::from_secs_f64(s)),
        None => None,
    };
    let limits = ClipLimits {
        frame: InputLimits {
            max_pixels: cmd.max_pixels,
            ..InputLimits::default()
        },
        max_frames: cmd.max_frames,
        ..ClipLimits::default()
    };
    let mut frames = read_frames(&cmd.input, &limits, cmd.ffmpeg.as_deref())?;
    if cmd.fps.is_some() {
        frames.fps = cmd.fps;
    }
    let init = match &cmd.init {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| input_error(path, e))?;
            Some(format::from_json(&text).map_err(|e| input_error(path, e))?)
        }
        None if !cmd.freeze_stroke.is_empty() || cmd.freeze != GroupFreeze::default() => {
            return Err(Failure {
                code: 2,
                message: "--freeze and --freeze-stroke hold strokes of a clip: give it with --init CLIP.json".into(),
            })
        }
        None => None,
    };
    let selected = backend::select(cmd.backend).map_err(|e| Failure {
        code: 2,
        message: format!("--backend {}: {e}", cmd.backend.as_str()),
    })?;
    let renderer = selected.renderer.as_ref();
    if !cmd.quiet {
        eprintln!(
            "linesplat: {} frames {}x{}, backend {} ({})",
            frames.images.len(),
            frames.images[0].width,
            frames.images[0].height,
            renderer.name(),
            selected.detail
        );
    }
    let opts = ClipOptions {
        vectorize: VectorizeOptions {
            time_limit,
            ..VectorizeOptions::default()
        },
        iterations: cmd.iterations,
        time_limit,
        tracker: cmd.tracker,
        ..ClipOptions::default()
    };
    let mut bar = progress_bar(!cmd.quiet);
    let (clip, report) = match (&init, &cmd.init) {
        (Some(c), Some(path)) => sequence::refit_clip(
            &frames,
            c,
            &cmd.freeze_stroke,
            cmd.freeze,
            &opts,
            renderer,
            &mut bar,
        )
        .map_err(|e| match e {
            sequence::RefitError::Fit(e) => input_error(&cmd.input[0], e),
            e => input_error(path, e),
        })?,
        _ => sequence::fit_clip(&frames, &opts, renderer, &mut bar)
            .map_err(|e| input_error(&cmd.input[0], e))?,
    };
    write_file(&cmd.output, format::to_json(&clip).as_bytes())?;
    if let Some(p) = &cmd.svg {
        write_file(p, svg::to_animated_svg(&clip).as_bytes())?;
    }
    if let Some(dir) = &cmd.frames {
        for (f, fr) in clip.frames.iter().enumerate() {
            let d = clip.frame(f);
            write_file(
                &dir.join(format!("{}.json", fr.name)),
                export::to_json(&d).as_bytes(),
            )?;
            write_file(
                &dir.join(format!("{}.svg", fr.name)),
                export::to_svg(&d).as_bytes(),
            )?;
        }
    }
    if !cmd.quiet {
        let worst = report.psnr.iter().copied().fold(f64::INFINITY, f64::min);
        let mean = report.psnr.iter().sum::<f64>() / report.psnr.len().max(1) as f64;
        eprintln!(
            "{}: {} frames, {} strokes, {} {}, keyframes {:?}, PSNR mean {:.2} dB (worst {:.2}){}, {:.2} s, {}",
            cmd.output.display(),
            clip.frames.len(),
            report.strokes,
            report.mode.as_str(),
            match cmd.tracker {
                Tracker::Geometric => "tracked",
                Tracker::Unmoved => "unmoved",
            },
            report.keyframes,
            mean,
            worst,
            if report.stopped_early { " (time limit: later frames carried only)" } else { "" },
            start.elapsed().as_secs_f64(),
            renderer.name()
        );
    }
    Ok(())
}
