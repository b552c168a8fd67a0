//! `linesplat video` end to end on clips the tests draw: strokes that drift and turn, one that
//! enters at frame 3 and one that leaves after frame 5. The strokes must keep their ids through
//! the clip, sit on their ink in every frame, enter and leave at the right frames; the clip, the
//! per-frame files and the animated SVG must be written and read back; bad clips must be clear
//! errors (exit 2, naming the file).

use kurbo::{ParamCurve, Point, Vec2};
use linesplat::engine::clip::format;
use linesplat::engine::export::read_drawing;
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{Drawing, Stroke};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output};

const SIZE: u32 = 192;
const FRAMES: usize = 8;
const ENTERS: usize = 3;
const LEAVES_AFTER: usize = 5;

/// The artist's strokes of frame `f`: (name, control points).
fn truth(f: usize) -> Vec<(&'static str, Vec<Point>)> {
    let shift = Vec2::new(5.0 * f as f64, 2.0 * f as f64);
    let turn = 0.03 * f as f64;
    let mv = |pts: &[(f64, f64)]| -> Vec<Point> {
        let c = Point::new(70.0, 90.0);
        pts.iter()
            .map(|&(x, y)| {
                let v = Point::new(x, y) - c;
                let (s, co) = turn.sin_cos();
                c + Vec2::new(co * v.x - s * v.y, s * v.x + co * v.y) + shift
            })
            .collect()
    };
    let mut out = vec![
        (
            "a",
            mv(&[(25.0, 40.0), (50.0, 25.0), (80.0, 55.0), (110.0, 42.0)]),
        ),
        (
            "b",
            mv(&[(25.0, 95.0), (55.0, 80.0), (85.0, 115.0), (110.0, 100.0)]),
        ),
    ];
    if f <= LEAVES_AFTER {
        out.push((
            "leaves",
            mv(&[(30.0, 150.0), (55.0, 140.0), (80.0, 160.0), (100.0, 145.0)]),
        ));
    }
    if f >= ENTERS {
        out.push((
            "enters",
            vec![
                Point::new(150.0, 30.0) + shift * 0.3,
                Point::new(160.0, 60.0) + shift * 0.3,
                Point::new(140.0, 90.0) + shift * 0.3,
                Point::new(155.0, 125.0) + shift * 0.3,
            ],
        ));
    }
    out
}

fn draw(f: usize) -> Vec<u8> {
    let mut d = Drawing::new(SIZE, SIZE);
    for (_, pts) in truth(f) {
        d.push(Stroke::new(0, pts, 4.0));
    }
    CpuRenderer::new().render(&d).unwrap().to_png().unwrap()
}

fn linesplat(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_linesplat"))
        .args(args)
        .output()
        .expect("run linesplat")
}

/// `linesplat video ARGS --backend cpu --quiet`, which must succeed.
fn video_ok(args: &[&std::ffi::OsStr]) {
    let mut all = vec![os("video")];
    all.extend_from_slice(args);
    all.extend([os("--backend"), os("cpu"), os("--quiet")]);
    let r = linesplat(&all);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// Distance from `p` to the nearest point of the truth stroke.
fn dist_to(pts: &[Point], p: Point) -> f64 {
    let c = kurbo::CubicBez::new(pts[0], pts[1], pts[2], pts[3]);
    (0..=200)
        .map(|k| c.eval(k as f64 / 200.0).distance(p))
        .fold(f64::INFINITY, f64::min)
}

/// The truth stroke that a drawn stroke lies on (mean distance under 1.5 px), by name.
fn lies_on(f: usize, s: &Stroke) -> Option<&'static str> {
    let samples: Vec<Point> = s
        .segments()
        .flat_map(|seg| (0..=10).map(move |k| seg.eval(k as f64 / 10.0)))
        .collect();
    truth(f)
        .into_iter()
        .map(|(name, pts)| {
            let mean =
                samples.iter().map(|&p| dist_to(&pts, p)).sum::<f64>() / samples.len() as f64;
            (name, mean)
        })
        .filter(|(_, m)| *m < 1.5)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(n, _)| n)
}

#[test]
fn a_clip_keeps_stroke_ids_and_strokes_enter_and_leave_on_their_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("frames");
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&input).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    for f in 0..FRAMES {
        std::fs::write(input.join(format!("shot_{f:03}.png")), draw(f)).unwrap();
    }
    let clip = tmp.path().join("clip.json");
    let anim = tmp.path().join("anim.svg");
    video_ok(&[
        input.as_os_str(),
        os("-o"),
        clip.as_os_str(),
        os("--frames"),
        out.as_os_str(),
        os("--svg"),
        anim.as_os_str(),
        os("--fps"),
        os("8"),
    ]);

    // Per frame: which truth stroke each id lies on.
    let mut id_of: std::collections::BTreeMap<&str, BTreeSet<u64>> = Default::default();
    let mut seen = Vec::new();
    for f in 0..FRAMES {
        let stem = format!("shot_{f:03}");
        let d = read_drawing(&std::fs::read(out.join(format!("{stem}.json"))).unwrap()).unwrap();
        assert!(out.join(format!("{stem}.svg")).exists());
        let mut names = BTreeSet::new();
        for s in &d.strokes {
            let name = lies_on(f, s)
                .unwrap_or_else(|| panic!("frame {f}: stroke {} lies on no ink", s.id));
            id_of.entry(name).or_default().insert(s.id);
            names.insert(name);
        }
        let want: BTreeSet<&str> = truth(f).into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names, want,
            "frame {f}: every artist stroke, and only those"
        );
        seen.push(d.strokes.iter().map(|s| s.id).collect::<BTreeSet<u64>>());
    }
    for (name, ids) in &id_of {
        assert_eq!(ids.len(), 1, "{name} kept one id through the clip: {ids:?}");
    }
    let enters = *id_of["enters"].iter().next().unwrap();
    let leaves = *id_of["leaves"].iter().next().unwrap();
    for (f, ids) in seen.iter().enumerate() {
        assert_eq!(ids.contains(&enters), f >= ENTERS, "frame {f}");
        assert_eq!(ids.contains(&leaves), f <= LEAVES_AFTER, "frame {f}");
    }

    // The clip reads back and gives the same frames.
    let c = format::from_json(&std::fs::read_to_string(&clip).unwrap()).unwrap();
    assert_eq!(c.frames.len(), FRAMES);
    assert_eq!(c.fps, Some(8.0));
    assert_eq!(c.frames[2].name, "shot_002");
    assert!((c.frames[2].time - 0.25).abs() < 1e-12);
    let f4 = read_drawing(&std::fs::read(out.join("shot_004.json")).unwrap()).unwrap();
    assert_eq!(c.frame(4), f4);
    // One frame of it renders.
    let png = tmp.path().join("f4.png");
    let r = linesplat(&[
        os("render"),
        clip.as_os_str(),
        os("--frame"),
        os("4"),
        os("-o"),
        png.as_os_str(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (SIZE, SIZE));
    let r = linesplat(&[
        os("render"),
        clip.as_os_str(),
        os("--frame"),
        os("8"),
        os("-o"),
        png.as_os_str(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("the clip has 8 frames"));

    // The animated SVG: one path per stroke, its d and opacity animated over 1 s at 8 fps.
    let svg = std::fs::read_to_string(&anim).unwrap();
    assert_eq!(svg.matches("<path ").count(), c.drawing.strokes.len());
    assert_eq!(
        svg.matches(r#"attributeName="d" dur="1s""#).count(),
        c.drawing.strokes.len()
    );
    assert!(svg.contains(r#"attributeName="opacity""#));
    usvg::Tree::from_str(&svg, &usvg::Options::default()).expect("the animated SVG parses");
}

#[test]
fn an_animated_gif_is_a_clip() {
    use image::codecs::gif::GifEncoder;
    use image::{Delay, Frame};
    let tmp = tempfile::tempdir().unwrap();
    let gif = tmp.path().join("clip.gif");
    {
        let mut e = GifEncoder::new(std::fs::File::create(&gif).unwrap());
        for f in 0..3 {
            let img = image::load_from_memory(&draw(f)).unwrap().to_rgba8();
            e.encode_frame(Frame::from_parts(
                img,
                0,
                0,
                Delay::from_numer_denom_ms(100, 1),
            ))
            .unwrap();
        }
    }
    let clip = tmp.path().join("clip.json");
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    video_ok(&[
        gif.as_os_str(),
        os("-o"),
        clip.as_os_str(),
        os("--frames"),
        out.as_os_str(),
    ]);
    let c = format::from_json(&std::fs::read_to_string(&clip).unwrap()).unwrap();
    assert_eq!(c.frames.len(), 3);
    assert_eq!(
        c.fps,
        Some(10.0),
        "the GIF's own rate (GIF delays are in centiseconds)"
    );
    for f in 0..3 {
        assert!(out.join(format!("frame_{f:05}.json")).exists());
    }
}

fn refused(args: &[&std::ffi::OsStr], names: &Path, says: &str) {
    let r = linesplat(args);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&names.display().to_string()),
        "names the file: {err}"
    );
    assert!(err.contains(says), "says {says:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_clips_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("clip.json");
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), "no frames here").unwrap();
    refused(
        &[os("video"), empty.as_os_str(), os("-o"), clip.as_os_str()],
        &empty,
        "has no images",
    );

    let mixed = tmp.path().join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    std::fs::write(mixed.join("a.png"), draw(0)).unwrap();
    let small = image::RgbaImage::from_pixel(64, 64, image::Rgba([255, 255, 255, 255]));
    small.save(mixed.join("b.png")).unwrap();
    refused(
        &[os("video"), mixed.as_os_str(), os("-o"), clip.as_os_str()],
        &mixed,
        "every frame must have one size",
    );

    let mp4 = tmp.path().join("clip.mp4");
    let mut bytes = vec![0, 0, 0, 24];
    bytes.extend_from_slice(b"ftypisom\0\0\0\0");
    std::fs::write(&mp4, bytes).unwrap();
    refused(
        &[
            os("video"),
            mp4.as_os_str(),
            os("-o"),
            clip.as_os_str(),
            os("--ffmpeg"),
            os("/nonexistent/ffmpeg"),
        ],
        &mp4,
        "needs FFmpeg",
    );

    let truncated = tmp.path().join("cut.png");
    let png = draw(0);
    std::fs::write(&truncated, &png[..png.len() / 3]).unwrap();
    let whole = tmp.path().join("whole.png");
    std::fs::write(&whole, &png).unwrap();
    refused(
        &[
            os("video"),
            whole.as_os_str(),
            truncated.as_os_str(),
            os("-o"),
            clip.as_os_str(),
        ],
        &truncated,
        "cannot decode",
    );

    refused(
        &[
            os("video"),
            whole.as_os_str(),
            os("-o"),
            clip.as_os_str(),
            os("--fps"),
            os("0"),
        ],
        Path::new("--fps"),
        "expected a rate",
    );
    // --frame on a drawing, and a clip without --frame.
    let d = tmp.path().join("d.json");
    std::fs::write(&d, linesplat::engine::export::to_json(&Drawing::new(8, 8))).unwrap();
    let png_out = tmp.path().join("o.png");
    refused(
        &[
            os("render"),
            d.as_os_str(),
            os("--frame"),
            os("0"),
            os("-o"),
            png_out.as_os_str(),
        ],
        &d,
        "--frame is for clips",
    );
    assert!(!clip.exists(), "nothing written on an error");
}

#[test]
fn the_clip_schema_accepts_what_video_writes() {
    let schema: serde_json::Value =
        serde_json::from_str(include_str!("../../schema/clip-v1.schema.json")).unwrap();
    jsonschema::meta::validate(&schema).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let drawing: serde_json::Value =
        serde_json::from_str(include_str!("../../schema/drawing-v1.schema.json")).unwrap();
    let drawing = jsonschema::validator_for(&drawing).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("frames");
    std::fs::create_dir_all(&input).unwrap();
    for f in 0..4 {
        std::fs::write(input.join(format!("f{f}.png")), draw(f)).unwrap();
    }
    let clip = tmp.path().join("clip.json");
    video_ok(&[
        input.as_os_str(),
        os("-o"),
        clip.as_os_str(),
        os("--iterations"),
        os("5"),
    ]);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&clip).unwrap()).unwrap();
    let errors: Vec<String> = validator.iter_errors(&doc).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{errors:?}");
    let errors: Vec<String> = drawing
        .iter_errors(&doc["drawing"])
        .map(|e| e.to_string())
        .collect();
    assert!(errors.is_empty(), "{errors:?}");
    let mut bad = doc.clone();
    bad["tracks"][0]["visibility"][0][0] = serde_json::json!(2.0);
    assert!(!validator.is_valid(&bad));
    assert!(
        format::from_json(&bad.to_string()).is_err(),
        "the reader refuses it too"
    );
}

/// The ffmpeg program, if it runs here; a skip line otherwise (a failure under `CI=true`).
fn ffmpeg() -> bool {
    let runs = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !runs {
        assert!(
            !std::env::var("CI").is_ok_and(|v| v == "true" || v == "1"),
            "ffmpeg is needed here (CI installs Debian's ffmpeg) but does not run"
        );
        eprintln!("skipped: ffmpeg is not installed");
    }
    runs
}

#[test]
fn a_video_file_made_by_ffmpeg_is_a_clip_and_its_limits_hold_before_decoding() {
    if !ffmpeg() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    for f in 0..FRAMES {
        std::fs::write(tmp.path().join(format!("f{f:03}.png")), draw(f)).unwrap();
    }
    let mp4 = tmp.path().join("clip.mp4");
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "8", "-i"])
        .arg(tmp.path().join("f%03d.png"))
        .args(["-c:v", "libx264", "-crf", "12", "-pix_fmt", "yuv420p"])
        .arg(&mp4)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let clip = tmp.path().join("clip.json");
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    video_ok(&[
        mp4.as_os_str(),
        os("-o"),
        clip.as_os_str(),
        os("--frames"),
        out.as_os_str(),
    ]);
    let c = format::from_json(&std::fs::read_to_string(&clip).unwrap()).unwrap();
    assert_eq!(c.frames.len(), FRAMES);
    assert_eq!(c.fps, Some(8.0), "the video's rate is kept");
    for f in 0..FRAMES {
        let d =
            read_drawing(&std::fs::read(out.join(format!("frame_{f:05}.json"))).unwrap()).unwrap();
        let names: BTreeSet<&str> = d.strokes.iter().filter_map(|s| lies_on(f, s)).collect();
        let want: BTreeSet<&str> = truth(f).into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, want, "frame {f} of the decoded video");
    }
    // Past the frame limit: refused from the container's count, before decoding.
    refused(
        &[
            os("video"),
            mp4.as_os_str(),
            os("-o"),
            clip.as_os_str(),
            os("--max-frames"),
            os("4"),
        ],
        &mp4,
        "more than 4 frames",
    );
    // A truncated file.
    let bytes = std::fs::read(&mp4).unwrap();
    let cut = tmp.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let r = linesplat(&[os("video"), cut.as_os_str(), os("-o"), clip.as_os_str()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cut.mp4") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn an_edited_clip_fits_again_and_a_frozen_stroke_moved_in_the_base_moves_in_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("frames");
    std::fs::create_dir_all(&input).unwrap();
    for f in 0..5 {
        std::fs::write(input.join(format!("s{f}.png")), draw(f)).unwrap();
    }
    let first = tmp.path().join("first.json");
    video_ok(&[input.as_os_str(), os("-o"), first.as_os_str()]);
    let c = format::from_json(&std::fs::read_to_string(&first).unwrap()).unwrap();
    // The artist moves stroke "b" down 12 px in the base drawing.
    let k = c
        .drawing
        .strokes
        .iter()
        .position(|s| lies_on(0, s) == Some("b"))
        .expect("stroke b");
    let id = c.drawing.strokes[k].id;
    let mut edited = c.clone();
    for p in &mut edited.drawing.strokes[k].points {
        p.y += 12.0;
    }
    let edited_path = tmp.path().join("edited.json");
    std::fs::write(&edited_path, format::to_json(&edited)).unwrap();
    let again = tmp.path().join("again.json");
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    video_ok(&[
        input.as_os_str(),
        os("--init"),
        edited_path.as_os_str(),
        os("--freeze-stroke"),
        os(&id.to_string()),
        os("-o"),
        again.as_os_str(),
        os("--frames"),
        out.as_os_str(),
    ]);
    let a = format::from_json(&std::fs::read_to_string(&again).unwrap()).unwrap();
    assert_eq!(a.drawing, edited.drawing, "the base drawing is kept");
    for f in 0..5 {
        let d = read_drawing(&std::fs::read(out.join(format!("s{f}.json"))).unwrap()).unwrap();
        let ids: Vec<u64> = d.strokes.iter().map(|s| s.id).collect();
        let before: Vec<u64> = c.frame(f).strokes.iter().map(|s| s.id).collect();
        assert_eq!(ids, before, "frame {f}: the same strokes, the same ids");
        let moved = d.strokes.iter().find(|s| s.id == id).unwrap();
        assert_eq!(
            moved.points,
            edited.points_at(k, f),
            "frame {f}: the frozen stroke is where the edit put it"
        );
        for s in d.strokes.iter().filter(|s| s.id != id) {
            assert!(
                lies_on(f, s).is_some(),
                "frame {f}: stroke {} on its ink",
                s.id
            );
        }
    }
    // An unknown frozen stroke, and a clip of other frames, are errors naming the clip.
    let r = linesplat(&[
        os("video"),
        input.as_os_str(),
        os("--init"),
        edited_path.as_os_str(),
        os("--freeze-stroke"),
        os("9999"),
        os("-o"),
        again.as_os_str(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("frozen stroke 9999 is not in the clip"));
    std::fs::remove_file(input.join("s4.png")).unwrap();
    let r = linesplat(&[
        os("video"),
        input.as_os_str(),
        os("--init"),
        edited_path.as_os_str(),
        os("-o"),
        again.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("edited.json") && err.contains("5 frames but 4"),
        "{err}"
    );
}

/// A short stroke (too little ink for the forward pass to make a keyframe of) that appears at
/// frame 2: the worst frame after the forward pass becomes a keyframe, and the stroke joins
/// from there, tracked both ways, showing in the frames its ink is in and only those.
#[test]
fn a_stroke_too_small_for_the_forward_pass_joins_from_the_worst_frame() {
    use linesplat::engine::clip::frames::Frames;
    use linesplat::engine::clip::sequence::{fit_clip, ClipOptions};
    const N: usize = 6;
    const APPEARS: usize = 2;
    let frame = |f: usize| {
        let o = Vec2::new(2.0 * f as f64, 1.0 * f as f64);
        let mut d = Drawing::new(128, 128);
        for pts in [
            [(15.0, 30.0), (35.0, 15.0), (55.0, 45.0), (80.0, 30.0)],
            [(15.0, 80.0), (40.0, 65.0), (60.0, 95.0), (85.0, 80.0)],
        ] {
            d.push(Stroke::new(
                0,
                pts.iter().map(|&(x, y)| Point::new(x, y) + o).collect(),
                4.0,
            ));
        }
        if f >= APPEARS {
            let p = Point::new(100.0, 110.0) + o * 0.5;
            d.push(Stroke::new(
                0,
                (0..4).map(|k| p + Vec2::new(3.0 * k as f64, 0.0)).collect(),
                3.0,
            ));
        }
        CpuRenderer::new().render(&d).unwrap()
    };
    let frames = Frames {
        names: (0..N).map(|f| format!("f{f}")).collect(),
        images: (0..N).map(frame).collect(),
        fps: None,
    };
    let mut quiet = |_: &_| std::ops::ControlFlow::Continue(());
    let (clip, report) = fit_clip(
        &frames,
        &ClipOptions::default(),
        &CpuRenderer::new(),
        &mut quiet,
    )
    .unwrap();
    eprintln!("keyframes {:?}, psnr {:?}", report.keyframes, report.psnr);
    assert_eq!(report.keyframes.len(), 2, "{:?}", report.keyframes);
    let late = report.keyframes[1];
    assert!(late >= APPEARS, "{late}");
    // The short stroke: the one near (100, 110) in the last frame.
    let near = |d: &Drawing| {
        d.strokes
            .iter()
            .find(|s| s.points[0].distance(Point::new(100.0, 110.0)) < 12.0)
            .map(|s| s.id)
    };
    let id = near(&clip.frame(N - 1)).expect("the short stroke is in the last frame");
    for f in 0..N {
        let shows = clip.frame(f).strokes.iter().any(|s| s.id == id);
        assert_eq!(shows, f >= APPEARS, "frame {f} (keyframe {late})");
    }
}
