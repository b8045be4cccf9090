//! A hand-written SVG trajectory plot: ground truth vs the aligned estimate, top view on the two
//! axes along which the ground truth extends most.

use std::fmt::Write as _;

use super::pose::{trans, Trajectory};

/// An SVG of the ground-truth and estimated camera paths, projected on the two axes along which
/// the ground truth extends most, titled `title`.
pub fn trajectory_svg(gt: &Trajectory, est: &Trajectory, title: &str) -> String {
    let g: Vec<[f64; 3]> = gt.poses.iter().map(|p| trans(p).into()).collect();
    let e: Vec<[f64; 3]> = est.poses.iter().map(|p| trans(p).into()).collect();
    // the two axes of largest ground-truth extent
    let ext = |k: usize| {
        let (lo, hi) = g
            .iter()
            .chain(&e)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p[k]), b.max(p[k]))
            });
        hi - lo
    };
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| ext(b).total_cmp(&ext(a)));
    let (ax, ay) = (axes[0].min(axes[1]), axes[0].max(axes[1]));
    let pts: Vec<(f64, f64)> = g.iter().chain(&e).map(|p| (p[ax], p[ay])).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-9);
    let (w, m) = (600.0, 40.0);
    let map = |x: f64, y: f64| {
        (
            m + (x - x0) / span * (w - 2.0 * m),
            w - m - (y - y0) / span * (w - 2.0 * m),
        )
    };
    let poly = |v: &[[f64; 3]]| {
        v.iter()
            .map(|p| {
                let (x, y) = map(p[ax], p[ay]);
                format!("{x:.2},{y:.2}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let names = ["x", "y", "z"];
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#,
        h = w + 30.0
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let esc = title.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let _ = writeln!(
        s,
        r#"<text x="{m}" y="24" font-family="sans-serif" font-size="14">{esc}</text>"#
    );
    let _ = writeln!(
        s,
        r#"<polyline fill="none" stroke="black" stroke-width="2" points="{}"/>"#,
        poly(&g)
    );
    let _ = writeln!(
        s,
        r##"<polyline fill="none" stroke="#1f77b4" stroke-width="1.5" stroke-dasharray="5,3" points="{}"/>"##,
        poly(&e)
    );
    let _ = writeln!(
        s,
        r#"<text x="{m}" y="{}" font-family="sans-serif" font-size="12">black: ground truth, blue dashed: estimate (aligned); axes {} (right) / {} (up), span {span:.3} m</text>"#,
        w + 15.0,
        names[ax],
        names[ay]
    );
    s.push_str("</svg>\n");
    s
}
