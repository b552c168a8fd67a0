#[path = "../benches/common/line_art.rs"]
mod line_art;
use linesplat::core::splat;
fn main() {
    let d = line_art::line_art(512, 512.0, 100, 7);
    let mut sp = splat::Splats::default();
    let t = std::time::Instant::now();
    for _ in 0..400 {
        splat::expand_samples_into(&d, &mut sp);
    }
    println!("{:.3} ms", t.elapsed().as_secs_f64() * 1e3 / 400.0);
}
