//! Property-based fuzzing on stable Rust (proptest, with shrinking): image decoding under
//! limits, JSON v1 import and SVG import, and a clip's inputs (animated GIFs under the clip's
//! limits, clip JSON v1), on random bytes and on mutations of valid files. Every
//! case must end without a panic, within [`CASE_SECONDS`], in a drawing that validates or an
//! error with a message. The decoder's limits must hold on whatever it accepts.
//!
//! Cases per target: `LINESPLAT_FUZZ_CASES` (default [`DEFAULT_CASES`], a bounded CI run).
//! proptest keeps every failure it finds in `tests/engine/fuzz.proptest-regressions` and runs
//! those cases first on every later run.

use kurbo::Point;
use linesplat::engine::export::{read_drawing, to_json, to_svg};
use linesplat::engine::input::{decode_image, InputLimits};
use linesplat::engine::render::{cpu::CpuRenderer, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};
use proptest::prelude::*;
use std::time::{Duration, Instant};

/// Cases per target when `LINESPLAT_FUZZ_CASES` is not set.
const DEFAULT_CASES: u32 = 400;
/// Longest time one case may take.
const CASE_SECONDS: f64 = 5.0;

fn config() -> ProptestConfig {
    let cases = std::env::var("LINESPLAT_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    ProptestConfig {
        cases,
        // Shrinking a slow case would take long: a failure is kept as it is found.
        max_shrink_time: 30_000,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::Direct(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/tests/engine/fuzz.proptest-regressions"
            )),
        )),
        ..ProptestConfig::default()
    }
}

/// Small limits, so that a header claiming a huge image is refused before decoding.
fn limits() -> InputLimits {
    InputLimits {
        max_pixels: 1 << 20,
        max_side: 2048,
    }
}

fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    let took = t.elapsed();
    assert!(
        took < Duration::from_secs_f64(CASE_SECONDS),
        "{what} took {took:?}"
    );
    out
}

/// A small drawing: a constant-width stroke, a tapered textured one, a closed loop.
fn small_drawing() -> Drawing {
    let mut d = Drawing::new(64, 48);
    d.push(Stroke::new(
        1,
        vec![
            Point::new(5.0, 10.0),
            Point::new(20.0, 2.0),
            Point::new(40.0, 20.0),
            Point::new(58.0, 8.0),
        ],
        3.0,
    ));
    let mut t = Stroke::new(
        2,
        vec![
            Point::new(6.0, 40.0),
            Point::new(20.0, 25.0),
            Point::new(40.0, 45.0),
            Point::new(58.0, 30.0),
        ],
        4.0,
    );
    t.width = vec![0.5, 6.0, -5.0];
    t.texture = Texture {
        rows: 2,
        cols: 4,
        logits: vec![3.0, -1.0, 2.0, 0.5, -2.0, 1.0, 4.0, -0.5],
        k: 1.0,
        d: 0.0,
    };
    d.push(t);
    let mut ring = Stroke::new(
        3,
        vec![
            Point::new(30.0, 30.0),
            Point::new(36.0, 30.0),
            Point::new(36.0, 24.0),
            Point::new(30.0, 24.0),
            Point::new(24.0, 24.0),
            Point::new(24.0, 30.0),
            Point::new(30.0, 30.0),
        ],
        1.5,
    );
    ring.closed = true;
    d.push(ring);
    d
}

/// Valid files of every accepted format, of a small drawing.
fn images() -> Vec<Vec<u8>> {
    let d = small_drawing();
    let grey = CpuRenderer::new().render(&d).unwrap();
    let img = image::GrayImage::from_fn(grey.width, grey.height, |x, y| {
        image::Luma([(grey.get(x, y).clamp(0.0, 1.0) * 255.0) as u8])
    });
    let mut out = Vec::new();
    for f in [
        image::ImageFormat::Png,
        image::ImageFormat::Jpeg,
        image::ImageFormat::Bmp,
        image::ImageFormat::Gif,
        image::ImageFormat::Tiff,
        image::ImageFormat::WebP,
    ] {
        let mut c = std::io::Cursor::new(Vec::new());
        // GIF and WebP take colour only.
        let dynimg = if matches!(f, image::ImageFormat::WebP | image::ImageFormat::Gif) {
            image::DynamicImage::ImageRgba8(image::DynamicImage::ImageLuma8(img.clone()).to_rgba8())
        } else {
            image::DynamicImage::ImageLuma8(img.clone())
        };
        dynimg.write_to(&mut c, f).unwrap();
        out.push(c.into_inner());
    }
    out
}

/// A mutation of `bytes`: flipped bytes, a cut, an insertion, or a run overwritten (headers
/// and sizes included).
#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Fill(usize, usize, u8),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let one = prop_oneof![
        4 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        1 => any::<usize>().prop_map(Edit::Truncate),
        2 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, v)| Edit::Insert(i, v)),
        1 => (any::<usize>(), 1usize..64, prop_oneof![Just(0u8), Just(0xff), any::<u8>()])
            .prop_map(|(i, n, b)| Edit::Fill(i, n, b)),
    ];
    proptest::collection::vec(one, 1..6)
}

fn apply(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = bytes.len().max(1);
        match e {
            Edit::Set(i, b) => {
                if !bytes.is_empty() {
                    bytes[i % n] = *b;
                }
            }
            Edit::Truncate(i) => bytes.truncate(i % n),
            Edit::Insert(i, v) => {
                let at = i % (bytes.len() + 1);
                bytes.splice(at..at, v.iter().copied());
            }
            Edit::Fill(i, k, b) => {
                let at = i % n;
                for x in bytes.iter_mut().skip(at).take(*k) {
                    *x = *b;
                }
            }
        }
    }
    bytes
}

fn check_decode(bytes: &[u8]) {
    let l = limits();
    match timed("decoding", || decode_image(bytes, &l)) {
        Ok(g) => {
            assert!(g.width >= 1 && g.height >= 1);
            assert!(u64::from(g.width) * u64::from(g.height) <= l.max_pixels);
            assert!(g.width <= l.max_side && g.height <= l.max_side);
            assert_eq!(g.data.len(), (g.width * g.height) as usize);
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

fn check_drawing(bytes: &[u8]) {
    match timed("reading a drawing", || read_drawing(bytes)) {
        Ok(d) => d.validate().expect("an imported drawing validates"),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn decoding_random_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        check_decode(&bytes);
    }

    #[test]
    fn decoding_mutated_images_never_panics(which in 0usize..6, e in edits()) {
        thread_local!(static IMAGES: Vec<Vec<u8>> = images());
        let bytes = IMAGES.with(|v| apply(v[which].clone(), &e));
        check_decode(&bytes);
    }

    #[test]
    fn reading_mutated_json_never_panics(e in edits()) {
        thread_local!(static JSON: Vec<u8> = to_json(&small_drawing()).into_bytes());
        let bytes = JSON.with(|j| apply(j.clone(), &e));
        check_drawing(&bytes);
    }

    #[test]
    fn reading_mutated_svg_never_panics(e in edits()) {
        thread_local!(static SVG: Vec<u8> = to_svg(&small_drawing()).into_bytes());
        let bytes = SVG.with(|j| apply(j.clone(), &e));
        check_drawing(&bytes);
    }

    #[test]
    fn reading_mutated_plain_svg_never_panics(e in edits()) {
        // Without its metadata, so that the mutations land in elements, paths and attributes
        // (the importer then reads the paths alone).
        thread_local!(static SVG: Vec<u8> = {
            let s = to_svg(&small_drawing());
            let (a, rest) = s.split_once("<metadata>").unwrap();
            let (_, b) = rest.split_once("</metadata>").unwrap();
            format!("{a}{b}").into_bytes()
        });
        let bytes = SVG.with(|j| apply(j.clone(), &e));
        check_drawing(&bytes);
    }

    #[test]
    fn reading_hostile_svg_never_panics(
        depth in 1usize..3000,
        entities in 0usize..12,
        number in prop_oneof![Just("1e308".to_string()), Just("-1e999".to_string()), Just("NaN".to_string()), any::<f64>().prop_map(|v| v.to_string())],
        transform in prop_oneof![Just(""), Just(" transform=\"scale(1e300)\""), Just(" transform=\"matrix(0 0 0 0 0 0)\""), Just(" transform=\"rotate(1e20)\"")],
    ) {
        // Deep nesting, entity expansion (a billion-laughs shape), huge numbers, degenerate
        // transforms.
        let mut s = String::from("<?xml version=\"1.0\"?>\n");
        if entities > 0 {
            s.push_str("<!DOCTYPE svg [<!ENTITY e0 \"lol\">");
            for k in 1..entities {
                s.push_str(&format!("<!ENTITY e{k} \"{}\">", format!("&e{};", k - 1).repeat(10)));
            }
            s.push_str("]>");
        }
        s.push_str("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"100\" height=\"100\">");
        s.push_str(&"<g>".repeat(depth));
        s.push_str(&format!(
            "<path d=\"M 1 1 C {number} 2 3 4 5 6\" stroke=\"#000\" stroke-width=\"{number}\"{transform}/>"
        ));
        if entities > 0 {
            s.push_str(&format!("<text>&e{};</text>", entities - 1));
        }
        s.push_str(&"</g>".repeat(depth));
        s.push_str("</svg>");
        check_drawing(s.as_bytes());
    }
}

/// A three-frame animated GIF of the small drawing moving.
fn animated_gif() -> Vec<u8> {
    use image::codecs::gif::GifEncoder;
    use image::{Delay, Frame};
    let mut out = Vec::new();
    {
        let mut e = GifEncoder::new(&mut out);
        for f in 0..3 {
            let mut d = small_drawing();
            for s in &mut d.strokes {
                for p in &mut s.points {
                    p.x += 3.0 * f as f64;
                }
            }
            let g = CpuRenderer::new().render(&d).unwrap();
            let img = image::RgbaImage::from_fn(g.width, g.height, |x, y| {
                let v = (g.get(x, y).clamp(0.0, 1.0) * 255.0) as u8;
                image::Rgba([v, v, v, 255])
            });
            e.encode_frame(Frame::from_parts(
                img,
                0,
                0,
                Delay::from_numer_denom_ms(100, 1),
            ))
            .unwrap();
        }
    }
    out
}

/// The small drawing as a clip of three frames.
fn clip_json() -> Vec<u8> {
    use linesplat::engine::clip::{format, Clip, ClipFrame, Track};
    let d = small_drawing();
    let tracks = d
        .strokes
        .iter()
        .map(|s| Track {
            id: s.id,
            displacement: (0..3)
                .map(|f| vec![kurbo::Vec2::new(f as f64, 0.5); s.points.len()])
                .collect(),
            visibility: (0..3)
                .map(|f| vec![if f == 1 { 0.0 } else { 1.0 }; s.segment_count()])
                .collect(),
        })
        .collect();
    let c = Clip {
        drawing: d,
        frames: (0..3)
            .map(|f| ClipFrame {
                name: format!("f{f}"),
                time: f as f64 / 10.0,
            })
            .collect(),
        fps: Some(10.0),
        tracks,
    };
    format::to_json(&c).into_bytes()
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn decoding_mutated_animations_never_panics(e in edits()) {
        use linesplat::engine::clip::frames::{decode_animation, ClipLimits};
        thread_local!(static GIF: Vec<u8> = animated_gif());
        let bytes = GIF.with(|g| apply(g.clone(), &e));
        let lim = ClipLimits { frame: limits(), max_frames: 8, ..ClipLimits::default() };
        match timed("decoding an animation", || decode_animation(&bytes, &lim)) {
            Ok(f) => {
                assert!(!f.images.is_empty() && f.images.len() <= 8);
                assert_eq!(f.names.len(), f.images.len());
                let (w, h) = (f.images[0].width, f.images[0].height);
                assert!(lim.frame.allows(w, h));
                assert!(f.images.iter().all(|i| (i.width, i.height) == (w, h)));
            }
            Err(e) => assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn reading_mutated_clips_never_panics(e in edits()) {
        use linesplat::engine::clip::format::from_json;
        thread_local!(static CLIP: Vec<u8> = clip_json());
        let bytes = CLIP.with(|c| apply(c.clone(), &e));
        let text = String::from_utf8_lossy(&bytes);
        match timed("reading a clip", || from_json(&text)) {
            Ok(c) => {
                c.validate().expect("a read clip validates");
                for f in 0..c.frames.len() {
                    c.frame(f).validate().expect("each frame validates");
                }
            }
            Err(e) => assert!(!e.to_string().is_empty()),
        }
    }
}
