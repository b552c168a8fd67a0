//! PNG output: `linesplat render` (JSON and SVG drawings to the canvas's size, bad input
//! refused with exit code 2) and the brush PNG (one band per textured stroke).

use super::rich_drawing;
use kurbo::Point;
use linesplat::engine::export::{self, brush, read_drawing, to_json, to_svg};
use linesplat::engine::stroke::{sigmoid, Drawing, Stroke, Texture};

/// `linesplat render` draws a JSON and an SVG drawing to a PNG of the canvas's size; bad
/// input (an empty file, a canvas too large to allocate, one over `--max-pixels`, a missing
/// file) exits with code 2 and a message naming the file and the problem, and writes nothing.
#[test]
fn cli_render_writes_pngs_and_refuses_bad_drawings() {
    let dir = std::env::temp_dir().join(format!("linesplat-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut d = Drawing::new(40, 30);
    d.push(Stroke::new(
        1,
        vec![
            Point::new(5.0, 15.0),
            Point::new(15.0, 15.0),
            Point::new(25.0, 15.0),
            Point::new(35.0, 15.0),
        ],
        3.0,
    ));
    let json = dir.join("line.json");
    let svg = dir.join("line.svg");
    std::fs::write(&json, to_json(&d)).unwrap();
    std::fs::write(&svg, to_svg(&d)).unwrap();
    let run = |input: &std::path::Path, out: &std::path::Path, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .arg("render")
            .arg(input)
            .arg("-o")
            .arg(out)
            .args(extra)
            .output()
            .unwrap()
    };
    for input in [&json, &svg] {
        let png = dir.join("out.png");
        let out = run(input, &png, &[]);
        assert!(out.status.success(), "{input:?}: {out:?}");
        let img = image::open(&png).unwrap().to_luma8();
        assert_eq!(img.dimensions(), (40, 30));
        assert!(img.get_pixel(20, 15).0[0] < 100, "the line is drawn");
        assert!(img.get_pixel(20, 2).0[0] > 240, "the paper is left white");
        std::fs::remove_file(&png).unwrap();
    }
    let empty = dir.join("empty.json");
    std::fs::write(&empty, " \n").unwrap();
    let huge = dir.join("huge.json");
    std::fs::write(&huge, to_json(&Drawing::new(100_000, 100_000))).unwrap();
    let missing = dir.join("missing.svg");
    for (input, extra, needle) in [
        (&empty, &[][..], "the input is empty"),
        (&huge, &[][..], "the canvas is 100000x100000"),
        (&json, &["--max-pixels", "1000"][..], "--max-pixels"),
        (&missing, &[][..], "missing.svg"),
    ] {
        let png = dir.join("refused.png");
        let out = run(input, &png, extra);
        assert_eq!(out.status.code(), Some(2), "{input:?} {extra:?}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let name = input.file_name().unwrap().to_string_lossy();
        assert!(err.contains(&*name) && err.contains(needle), "{err}");
        assert!(!png.exists(), "{input:?}: nothing written");
    }
    // An output in a folder that does not exist is refused before the render.
    let nowhere = dir.join("no-such-folder").join("out.png");
    let out = run(&json, &nowhere, &[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("out.png: cannot be written: the folder"),
        "{err}"
    );
    // Rendering over the drawing itself would destroy it.
    let out = run(&json, &json, &[]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is also the drawing"), "{err}");
    assert!(
        read_drawing(&std::fs::read(&json).unwrap()).is_ok(),
        "the drawing is kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn brush_png_has_one_band_per_textured_stroke() {
    let mut d = rich_drawing();
    assert_eq!(brush::brush_png(&Drawing::new(5, 5)).unwrap(), None);
    let mut small = Stroke::new(
        0,
        vec![
            Point::new(1.0, 1.0),
            Point::new(2.0, 2.0),
            Point::new(3.0, 3.0),
            Point::new(4.0, 4.0),
        ],
        1.0,
    );
    small.texture = Texture {
        rows: 2,
        cols: 1,
        logits: vec![-2.0, 3.0],
        k: 1.0,
        d: 0.0,
    };
    d.push(small);
    let png = export::brush_png(&d).unwrap().unwrap();
    let img = image::load_from_memory(&png).unwrap().to_luma_alpha8();
    assert_eq!(img.dimensions(), (32 * 8, 16 * 8 + 2 * 8));
    let tex = &d.strokes[2].texture;
    let alpha = |l: f64| (sigmoid(l) * 255.0).round() as u8;
    let ink = (0.1f64 * 255.0).round() as u8;
    for (r, c) in [(0, 0), (0, 31), (7, 12), (15, 31)] {
        let want = alpha(tex.logits[r * 32 + c]);
        for (dx, dy) in [(0, 0), (7, 7), (3, 5)] {
            let px = img.get_pixel(c as u32 * 8 + dx, r as u32 * 8 + dy).0;
            assert_eq!(px, [ink, want], "cell ({r}, {c})");
        }
    }
    // Second band under the first: 1 column wide, the rest transparent.
    assert_eq!(img.get_pixel(0, 128).0, [ink, alpha(-2.0)]);
    assert_eq!(img.get_pixel(7, 143).0, [ink, alpha(3.0)]);
    assert_eq!(img.get_pixel(8, 128).0[1], 0);
    let (bands, _, _) = brush::brush_layout(&d).unwrap();
    let ids: Vec<u64> = bands.iter().map(|b| b.stroke_id).collect();
    assert_eq!(ids, vec![9, 10]);
    assert_eq!(bands[1].y, 128);
}
