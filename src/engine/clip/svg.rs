//! The animated SVG of a clip: one `<path>` per stroke whose `d` and `opacity` are animated
//! with SMIL `<animate>` (discrete, one value per frame, at the clip's frame rate, looping).
//! The static attributes are frame 0, so any viewer without SMIL shows the first frame.
//!
//! Limits: each stroke is drawn as its centreline with a round-capped stroke of its mean
//! width, so a tapering stroke animates with a constant width (the per-frame SVGs of
//! `linesplat video --frames` draw the exact outlines); textures are drawn flat at their mean
//! opacity. Frames without a rate play at [`DEFAULT_FPS`].

use super::Clip;
use crate::engine::export::fmt_svg_num as n;
use kurbo::Point;
use std::fmt::Write as _;

/// Frame rate of a clip that has none.
pub const DEFAULT_FPS: f64 = 12.0;

fn path_d(p: &[Point]) -> String {
    let mut d = format!("M{} {}", n(p[0].x), n(p[0].y));
    for c in p[1..].chunks(3) {
        if c.len() == 3 {
            let _ = write!(
                d,
                "C{} {} {} {} {} {}",
                n(c[0].x),
                n(c[0].y),
                n(c[1].x),
                n(c[1].y),
                n(c[2].x),
                n(c[2].y)
            );
        }
    }
    d
}

fn grey(level: f64) -> String {
    let v = (level.clamp(0.0, 1.0) * 255.0).round() as u8;
    format!("#{v:02x}{v:02x}{v:02x}")
}

/// The animated SVG document.
pub fn to_animated_svg(c: &Clip) -> String {
    let d = &c.drawing;
    let frames = c.frames.len().max(1);
    let fps = c.fps.filter(|f| *f > 0.0).unwrap_or(DEFAULT_FPS);
    let dur = frames as f64 / fps;
    let key_times: Vec<String> = (0..frames).map(|f| n(f as f64 / frames as f64)).collect();
    let key_times = key_times.join(";");
    let mut o = String::new();
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#,
        w = d.width,
        h = d.height
    );
    let _ = writeln!(
        o,
        r#"<rect width="{}" height="{}" fill="{}"/>"#,
        d.width,
        d.height,
        grey(d.paper)
    );
    let _ = writeln!(
        o,
        r#"<g fill="none" stroke="{}" stroke-linecap="round" stroke-linejoin="round">"#,
        grey(d.ink)
    );
    for (k, s) in d.strokes.iter().enumerate() {
        let ds: Vec<String> = (0..c.frames.len())
            .map(|f| path_d(&c.points_at(k, f)))
            .collect();
        let op: Vec<String> = (0..c.frames.len())
            .map(|f| {
                if c.visible(k, f) {
                    n(s.texture.mean_opacity())
                } else {
                    "0".into()
                }
            })
            .collect();
        let _ = writeln!(
            o,
            r#"<path id="stroke-{}" d="{}" stroke-width="{}" opacity="{}">"#,
            s.id,
            ds[0],
            n(s.mean_full_width()),
            op[0]
        );
        let _ = writeln!(
            o,
            r#"<animate attributeName="d" dur="{}s" repeatCount="indefinite" calcMode="discrete" keyTimes="{key_times}" values="{}"/>"#,
            n(dur),
            ds.join(";")
        );
        let _ = writeln!(
            o,
            r#"<animate attributeName="opacity" dur="{}s" repeatCount="indefinite" calcMode="discrete" keyTimes="{key_times}" values="{}"/>"#,
            n(dur),
            op.join(";")
        );
        o.push_str("</path>\n");
    }
    o.push_str("</g>\n</svg>\n");
    o
}
