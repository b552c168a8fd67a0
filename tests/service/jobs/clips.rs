//! Clip jobs: an animated GIF, several still parts and an MP4 (made with the ffmpeg program)
//! submitted to `POST /v1/jobs`, fitted as one set of tracked strokes, and read back as the
//! clip, its animated SVG and each frame's drawing; their progress and preview events; and
//! the clips that must be refused (limits, bad frames, options a clip does not take), each
//! checked against openapi.yaml.

use super::*;
use kurbo::{Point, Vec2};
use linesplat::engine::clip::format;
use linesplat::engine::export::read_drawing;
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{Drawing, Stroke};

const SIZE: u32 = 112;
/// How far the strokes move each frame, px.
const STEP: Vec2 = Vec2::new(3.0, 1.0);

/// Frame `f` of the test clip: two strokes drifting by [`STEP`] a frame.
fn frame_drawing(f: usize) -> Drawing {
    let o = STEP * f as f64;
    let mut d = Drawing::new(SIZE, SIZE);
    for pts in [
        [(15.0, 30.0), (35.0, 15.0), (55.0, 45.0), (80.0, 30.0)],
        [(15.0, 75.0), (40.0, 60.0), (60.0, 90.0), (85.0, 75.0)],
    ] {
        d.push(Stroke::new(
            0,
            pts.iter().map(|&(x, y)| Point::new(x, y) + o).collect(),
            4.0,
        ));
    }
    d
}

fn frame_png(f: usize) -> Vec<u8> {
    CpuRenderer::new()
        .render(&frame_drawing(f))
        .unwrap()
        .to_png()
        .unwrap()
}

/// The clip as an animated GIF, 10 frames a second.
fn gif(frames: usize) -> Vec<u8> {
    gif_of(frames, frame_png)
}

fn gif_of(frames: usize, png: impl Fn(usize) -> Vec<u8>) -> Vec<u8> {
    animated_gif(&(0..frames).map(png).collect::<Vec<_>>())
}

/// A form of `files` (in order) and `options`.
fn clip_form(files: Vec<(Vec<u8>, &str)>, options: Option<&Value>) -> reqwest::multipart::Form {
    let mut f = reqwest::multipart::Form::new();
    for (i, (b, mime)) in files.into_iter().enumerate() {
        f = f.part(
            "file",
            reqwest::multipart::Part::bytes(b)
                .file_name(format!("part{i}"))
                .mime_str(mime)
                .unwrap(),
        );
    }
    if let Some(o) = options {
        f = f.part(
            "options",
            reqwest::multipart::Part::text(o.to_string())
                .mime_str("application/json")
                .unwrap(),
        );
    }
    f
}

/// GET a result; (status, content type, body).
async fn result(s: &TestServer, id: &str, query: &str, accept: &str) -> (u16, String, Vec<u8>) {
    let r = client()
        .get(s.url(&format!("/v1/jobs/{id}/result{query}")))
        .header("accept", accept)
        .send()
        .await
        .unwrap();
    let st = r.status().as_u16();
    let ct = r.headers()["content-type"].to_str().unwrap().to_string();
    let body = r.bytes().await.unwrap().to_vec();
    let json = ct
        .contains("json")
        .then(|| serde_json::from_slice(&body).unwrap());
    spec().check("GET", "/v1/jobs/{id}/result", st, &ct, json.as_ref());
    (st, ct, body)
}

/// Each event's data checked against its schema in openapi.yaml.
fn check_events(evs: &[Sse]) {
    for e in evs {
        let schema = match e.event.as_str() {
            "status" => "StatusEvent",
            "progress" => "ProgressEvent",
            "preview" => "PreviewEvent",
            "done" => "DoneEvent",
            "error" => "ErrorEvent",
            other => panic!("unknown event {other}"),
        };
        spec().validate(&spec().schema(schema), &e.json(), &e.event);
    }
}

/// Mean of a drawing's control points.
fn centre(pts: &[Point]) -> Point {
    let n = pts.len() as f64;
    let s = pts.iter().fold(Vec2::ZERO, |a, p| a + p.to_vec2());
    (s / n).to_point()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_animated_gif_is_one_clip_of_tracked_strokes_served_whole_and_by_frame() {
    let s = TestServer::start(|_| {}).await;
    let sp = spec();
    const N: usize = 4;
    let (st, _, v) = submit(
        sp,
        &s,
        clip_form(
            vec![(gif(N), "image/gif")],
            Some(&json!({"iterations": 30})),
        ),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(v["kind"], "clip");
    assert_eq!(v["input"]["frames"], N);
    assert_eq!(v["input"]["source"], "animation");
    assert_eq!(v["input"]["format"], "gif");
    assert!(
        (v["input"]["fps"].as_f64().unwrap() - 10.0).abs() < 1e-9,
        "{v}"
    );
    assert_eq!(v["options"]["outputs"], json!(["clip", "svg"]));
    let id = v["id"].as_str().unwrap().to_string();
    let evs = events(&s, &id, None).await;
    check_events(&evs);
    let progress: Vec<Value> = evs
        .iter()
        .filter(|e| e.event == "progress")
        .map(Sse::json)
        .collect();
    assert!(
        progress.iter().any(|p| p["stage"] == "keyframe"),
        "{progress:?}"
    );
    assert!(
        progress
            .iter()
            .any(|p| p["stage"] == "track" && p["frame"] == N - 1 && p["frames"] == N),
        "{progress:?}"
    );
    let previews: Vec<Value> = evs
        .iter()
        .filter(|e| e.event == "preview")
        .map(Sse::json)
        .collect();
    assert_eq!(
        previews.first().map(|p| p["stage"].clone()),
        Some(json!("keyframe"))
    );
    assert_eq!(
        previews.last().map(|p| p["stage"].clone()),
        Some(json!("final"))
    );
    let (st, job) = get_job(sp, &s, &id).await;
    assert_eq!(
        (st, job["status"].as_str()),
        (200, Some("succeeded")),
        "{job}"
    );
    let m = &job["metrics"];
    assert_eq!(
        (m["kind"].as_str(), m["frames"].as_u64()),
        (Some("clip"), Some(N as u64))
    );
    assert!(m["worst_psnr"].as_f64().unwrap() > 25.0, "{m}");
    assert_eq!(
        job["links"]["frame"]["json"],
        format!("/v1/jobs/{id}/result?format=json&frame={{n}}")
    );

    // The clip: two strokes with stable ids through every frame, following the ink.
    let (st, ct, body) = result(&s, &id, "?format=clip", "*/*").await;
    assert_eq!((st, ct.as_str()), (200, "application/json"));
    let clip = format::from_json(std::str::from_utf8(&body).unwrap()).expect("a clip");
    assert_eq!(clip.frames.len(), N);
    let ids: Vec<u64> = clip.drawing.strokes.iter().map(|s| s.id).collect();
    assert_eq!(ids.len(), 2, "{ids:?}");
    // Accept: application/json is the clip as well.
    let (_, _, same) = result(&s, &id, "", "application/json").await;
    assert_eq!(same, body);

    // Frame N-1 by itself: the same ids, moved by (N-1) steps from frame 0.
    let frame = |n: usize| {
        let s = &s;
        let id = &id;
        async move {
            let (st, ct, b) = result(s, id, &format!("?format=json&frame={n}"), "*/*").await;
            assert_eq!((st, ct.as_str()), (200, "application/json"));
            read_drawing(&b).expect("a drawing")
        }
    };
    let (first, last) = (frame(0).await, frame(N - 1).await);
    for k in &ids {
        let a = first
            .strokes
            .iter()
            .find(|s| s.id == *k)
            .expect("in frame 0");
        let b = last
            .strokes
            .iter()
            .find(|s| s.id == *k)
            .expect("in the last frame");
        let moved = centre(&b.points) - centre(&a.points);
        let want = STEP * (N - 1) as f64;
        assert!(
            (moved - want).hypot() < 2.0,
            "stroke {k} moved {moved:?}, the ink {want:?}"
        );
    }
    let (st, ct, svg) = result(&s, &id, "?format=svg&frame=1", "*/*").await;
    assert_eq!((st, ct.as_str()), (200, "image/svg+xml"));
    assert!(String::from_utf8(svg).unwrap().contains("stroke-"));
    let (st, ct, animated) = result(&s, &id, "?format=svg", "*/*").await;
    assert_eq!((st, ct.as_str()), (200, "image/svg+xml"));
    assert!(String::from_utf8(animated).unwrap().contains("<animate"));

    // Asking for what is not there says what is.
    for (q, want) in [
        ("?format=json", "format=json&frame=N"),
        (&format!("?format=json&frame={N}") as &str, "has 4 frames"),
        ("?format=brush", "stored: clip, svg"),
        ("?format=clip&frame=0", "json or svg"),
    ] {
        let (st, _, b) = result(&s, &id, q, "*/*").await;
        let p: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(
            (st, p["code"].as_str()),
            (404, Some("result_not_stored")),
            "{q}: {p}"
        );
        assert!(p["detail"].as_str().unwrap().contains(want), "{q}: {p}");
    }
    let (st, _, v) = submit(
        sp,
        &s,
        form(Some(frame_png(0)), Some(&json!({"iterations": 0}))),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{v}");
    let image = v["id"].as_str().unwrap().to_string();
    wait_job(&client(), &s, &image, T, terminal).await;
    let (st, _, b) = result(&s, &image, "?frame=0", "*/*").await;
    assert_eq!(st, 404, "{}", String::from_utf8_lossy(&b));
    assert!(String::from_utf8_lossy(&b).contains("only a clip job has frames"));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn still_parts_make_a_clip_and_bad_clips_are_refused_by_name() {
    let s = TestServer::start(|c| {
        c.clip_limits.max_frames = 3;
    })
    .await;
    let sp = spec();
    let pngs = |n: usize| {
        (0..n)
            .map(|f| (frame_png(f), "image/png"))
            .collect::<Vec<_>>()
    };
    let (st, _, v) = submit(
        sp,
        &s,
        clip_form(
            pngs(3),
            Some(&json!({"iterations": 5, "fps": 6, "outputs": ["clip"]})),
        ),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(
        (
            &v["kind"],
            &v["input"]["source"],
            &v["input"]["parts"],
            &v["input"]["fps"]
        ),
        (&json!("clip"), &json!("stills"), &json!(3), &json!(6.0))
    );
    let id = v["id"].as_str().unwrap().to_string();
    // Each part is kept as it came.
    let r = client()
        .get(s.url(&format!("/v1/jobs/{id}/input?part=2")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "image/png");
    assert_eq!(r.bytes().await.unwrap().to_vec(), frame_png(2));
    let (st, _, p) = call(
        sp,
        client().get(s.url(&format!("/v1/jobs/{id}/input?part=3"))),
        "GET",
        "/v1/jobs/{id}/input",
    )
    .await;
    assert_eq!(st, 404, "{p:?}");
    let job = wait_job(&client(), &s, &id, T, terminal).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["links"]["results"],
        json!({"clip": format!("/v1/jobs/{id}/result?format=clip")})
    );
    let (st, _, _) = result(&s, &id, "?format=svg", "*/*").await;
    assert_eq!(st, 404, "svg was not asked for");
    let (st, _, _) = result(&s, &id, "?frame=2", "*/*").await;
    assert_eq!(st, 200, "a frame's drawing comes from the clip");

    // A one-frame GIF is an image job.
    let (st, _, v) = submit(sp, &s, clip_form(vec![(gif(1), "image/gif")], None), &[]).await;
    assert_eq!((st, v["kind"].as_str()), (202, Some("image")), "{v}");

    let small = CpuRenderer::new()
        .render(&Drawing::new(40, 40))
        .unwrap()
        .to_png()
        .unwrap();
    let mut mixed = pngs(2);
    mixed.push((small, "image/png"));
    let mut empty_part = pngs(1);
    empty_part.push((Vec::new(), "image/png"));
    let cases: Vec<(&str, reqwest::multipart::Form, u16, &str, &str)> = vec![
        (
            "too many frames",
            clip_form(pngs(4), None),
            413,
            "clip_too_large",
            "more than 3 frames",
        ),
        (
            "a GIF of too many",
            clip_form(vec![(gif(4), "image/gif")], None),
            413,
            "clip_too_large",
            "more than 3 frames",
        ),
        (
            "mixed sizes",
            clip_form(mixed, None),
            422,
            "clip_undecodable",
            "every frame must have one size",
        ),
        (
            "an empty part",
            clip_form(empty_part, None),
            422,
            "empty_file",
            "file part 1",
        ),
        (
            "a part that is no image",
            clip_form(
                vec![
                    (frame_png(0), "image/png"),
                    (b"hello".to_vec(), "image/png"),
                ],
                None,
            ),
            415,
            "unsupported_image_format",
            "file part 1",
        ),
        (
            "init on a clip",
            clip_form(pngs(2), Some(&json!({"init": {"job": id}}))),
            422,
            "invalid_options",
            "init: clip jobs",
        ),
        (
            "brush on a clip",
            clip_form(pngs(2), Some(&json!({"outputs": ["clip", "brush"]}))),
            422,
            "invalid_options",
            "outputs",
        ),
        (
            "fps on an image",
            form(Some(frame_png(0)), Some(&json!({"fps": 5}))),
            422,
            "invalid_options",
            "fps",
        ),
        (
            "a bad fps",
            clip_form(pngs(2), Some(&json!({"fps": 0}))),
            422,
            "invalid_options",
            "fps",
        ),
    ];
    for (what, f, status, code, detail) in cases {
        let (st, _, p) = submit(sp, &s, f, &[]).await;
        assert_eq!(st, status, "{what}: {p}");
        assert_eq!(p["code"], code, "{what}: {p}");
        assert!(
            p["detail"].as_str().unwrap().contains(detail),
            "{what}: {p}"
        );
    }
    s.stop().await;
}

/// `ffmpeg` if it runs here (it must under CI).
fn ffmpeg() -> Option<&'static str> {
    let ok = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").is_err(),
            "ffmpeg is needed under CI (.ci/run installs it)"
        );
        say("skipped: ffmpeg is not installed");
    }
    ok.then_some("ffmpeg")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_mp4_is_decoded_by_ffmpeg_and_a_server_without_it_says_so() {
    let Some(ff) = ffmpeg() else { return };
    let dir = tempfile::tempdir().unwrap();
    for f in 0..3 {
        std::fs::write(dir.path().join(format!("f{f}.png")), frame_png(f)).unwrap();
    }
    let mp4 = dir.path().join("clip.mp4");
    let o = std::process::Command::new(ff)
        .args(["-v", "error", "-framerate", "8", "-i"])
        .arg(dir.path().join("f%d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "10"])
        .arg(&mp4)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mp4 = std::fs::read(&mp4).unwrap();
    let s = TestServer::start(|_| {}).await;
    let sp = spec();
    let (st, _, v) = submit(
        sp,
        &s,
        clip_form(
            vec![(mp4.clone(), "video/mp4")],
            Some(&json!({"iterations": 10})),
        ),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{v}");
    assert_eq!(
        (
            &v["input"]["format"],
            &v["input"]["source"],
            &v["input"]["frames"]
        ),
        (&json!("mp4"), &json!("video"), &json!(3))
    );
    assert!(
        (v["input"]["fps"].as_f64().unwrap() - 8.0).abs() < 1e-6,
        "{v}"
    );
    let id = v["id"].as_str().unwrap().to_string();
    let job = wait_job(&client(), &s, &id, T, terminal).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let r = client()
        .get(s.url(&format!("/v1/jobs/{id}/input")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "video/mp4");
    s.stop().await;

    let s = TestServer::start(|c| c.ffmpeg = Some("/nonexistent/ffmpeg".into())).await;
    let (st, _, p) = submit(sp, &s, clip_form(vec![(mp4, "video/mp4")], None), &[]).await;
    assert_eq!(
        (st, p["code"].as_str()),
        (415, Some("unsupported_image_format")),
        "{p}"
    );
    assert!(
        p["detail"].as_str().unwrap().contains("needs FFmpeg"),
        "{p}"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_clip_is_canceled_mid_frame() {
    let s = TestServer::start(|_| {}).await;
    let sp = spec();
    // Busy frames (30 strokes at 320 px): the keyframe's fit is still running when the cancel
    // comes.
    const N: usize = 3;
    let busy = gif_of(N, |f| png(320, 30, 7 + f as u64));
    let (st, _, v) = submit(
        sp,
        &s,
        clip_form(
            vec![(busy, "image/gif")],
            Some(&json!({"iterations": 2000})),
        ),
        &[],
    )
    .await;
    assert_eq!(st, 202, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    wait_job(&client(), &s, &id, T, |j| {
        j["progress"]["stage"] == "keyframe"
    })
    .await;
    let r = client()
        .post(s.url(&format!("/v1/jobs/{id}/cancel")))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let job = wait_job(&client(), &s, &id, T, terminal).await;
    assert_eq!(job["status"], "canceled", "{job}");
    assert_eq!(job["metrics"]["stopped"], "canceled", "{job}");
    assert_eq!(
        job["progress"]["frame"], 0,
        "stopped in the first frame's fit: {job}"
    );
    assert_eq!(job["links"]["results"], json!({}), "nothing stored: {job}");
    s.stop().await;
}
