//! The synthetic generator's ray caster: one ray per pixel through the room box and the capsule
//! bodies; camera-z depth, a Lambert-shaded textured colour and which person (if any) each pixel
//! sees.
//!
//! Pixel (u, v) (integer indices) looks along ((u − w/2)/f, (v − h/2)/f, 1) in camera axes — the
//! same pinhole the prior's unprojection uses (cx = W/2, cy = H/2 with integer u, v), so a GT
//! depth unprojected that way lands exactly on the surface it was rendered from.

use glam::{DMat3, DVec3};

use super::scene::{Capsule, Scene};

/// A rendered view.
pub struct View {
    /// Camera-z depth per pixel (metres), row-major.
    pub depth: Vec<f32>,
    /// RGB, 0..1 linear-ish, row-major, 3 per pixel.
    pub color: Vec<f32>,
    /// 0 = room, i + 1 = person i.
    pub person: Vec<u8>,
}

/// A ray–capsule hit: ray parameter (along a unit direction) and surface normal.
pub fn hit_capsule(ro: DVec3, rd: DVec3, c: &Capsule) -> Option<(f64, DVec3)> {
    let ba = c.b - c.a;
    let oa = ro - c.a;
    let baba = ba.dot(ba);
    let r2 = c.r * c.r;
    let sphere = |centre: DVec3| -> Option<f64> {
        let oc = ro - centre;
        let b = rd.dot(oc);
        let cc = oc.dot(oc) - r2;
        let h = b * b - cc;
        (h >= 0.0).then(|| -b - h.sqrt()).filter(|&t| t > 1e-6)
    };
    let t = if baba < 1e-12 {
        sphere(c.a)?
    } else {
        let bard = ba.dot(rd);
        let baoa = ba.dot(oa);
        let rdoa = rd.dot(oa);
        let oaoa = oa.dot(oa);
        let a = baba - bard * bard;
        let b = baba * rdoa - baoa * bard;
        let cc = baba * oaoa - baoa * baoa - r2 * baba;
        let h = b * b - a * cc;
        if h < 0.0 {
            return None;
        }
        let mut found = None;
        if a > 1e-12 {
            let t = (-b - h.sqrt()) / a;
            let y = baoa + t * bard;
            if y > 0.0 && y < baba && t > 1e-6 {
                found = Some(t);
            }
        }
        match found {
            Some(t) => t,
            None => {
                // the caps: the sphere at the end the body-hit fell beyond
                let ta = sphere(c.a);
                let tb = sphere(c.b);
                match (ta, tb) {
                    (Some(x), Some(y)) => x.min(y),
                    (Some(x), None) | (None, Some(x)) => x,
                    (None, None) => return None,
                }
            }
        }
    };
    let p = ro + rd * t;
    let s = if baba < 1e-12 {
        0.0
    } else {
        ((p - c.a).dot(ba) / baba).clamp(0.0, 1.0)
    };
    let n = (p - (c.a + ba * s)).normalize_or_zero();
    Some((t, n))
}

/// A bounding sphere of one person's capsules, to skip most rays cheaply.
struct Bound {
    centre: DVec3,
    r2: f64,
    from: usize,
    to: usize,
}

fn bounds(bodies: &[Capsule]) -> Vec<Bound> {
    let mut out: Vec<Bound> = Vec::new();
    let mut i = 0;
    while i < bodies.len() {
        let id = bodies[i].person;
        let mut j = i;
        while j < bodies.len() && bodies[j].person == id {
            j += 1;
        }
        let mut c = DVec3::ZERO;
        for b in &bodies[i..j] {
            c += b.a + b.b;
        }
        c /= (2 * (j - i)) as f64;
        let r = bodies[i..j]
            .iter()
            .map(|b| (b.a - c).length().max((b.b - c).length()) + b.r)
            .fold(0.0, f64::max);
        out.push(Bound {
            centre: c,
            r2: r * r,
            from: i,
            to: j,
        });
        i = j;
    }
    out
}

/// The nearest body hit along a unit ray: (t, normal, capsule index).
fn hit_bodies(ro: DVec3, rd: DVec3, bodies: &[Capsule], bs: &[Bound]) -> Option<(f64, DVec3, usize)> {
    let mut best: Option<(f64, DVec3, usize)> = None;
    for bd in bs {
        let oc = ro - bd.centre;
        let b = rd.dot(oc);
        if b * b - (oc.dot(oc) - bd.r2) < 0.0 {
            continue;
        }
        for (k, c) in bodies.iter().enumerate().take(bd.to).skip(bd.from) {
            if let Some((t, n)) = hit_capsule(ro, rd, c) {
                if best.is_none_or(|(bt, _, _)| t < bt) {
                    best = Some((t, n, k));
                }
            }
        }
    }
    best
}

/// The room surface a ray from inside the box leaves through: (t, surface index, normal, surface
/// coordinates). Surfaces: −x, +x, ceiling, floor, front, back.
fn hit_room(scene: &Scene, ro: DVec3, rd: DVec3) -> (f64, usize, DVec3, (f64, f64)) {
    let r = &scene.room;
    let mut best = (f64::INFINITY, 0usize);
    let axes = [
        (rd.x, ro.x, -r.half_w, r.half_w, 0usize),
        (rd.y, ro.y, r.ceil_y, r.floor_y, 2),
        (rd.z, ro.z, r.z0, r.z1, 4),
    ];
    for (d, o, lo, hi, s) in axes {
        if d > 1e-12 {
            let t = (hi - o) / d;
            if t < best.0 {
                best = (t, s + 1);
            }
        } else if d < -1e-12 {
            let t = (lo - o) / d;
            if t < best.0 {
                best = (t, s);
            }
        }
    }
    let (t, s) = best;
    let p = ro + rd * t;
    let (n, uv) = match s {
        0 => (DVec3::X, (p.z, p.y)),
        1 => (-DVec3::X, (p.z, p.y)),
        2 => (DVec3::Y, (p.x, p.z)),
        3 => (-DVec3::Y, (p.x, p.z)),
        4 => (DVec3::Z, (p.x, p.y)),
        _ => (-DVec3::Z, (p.x, p.y)),
    };
    (t, s, n, uv)
}

fn shade(scene: &Scene, albedo: [f64; 3], n: DVec3) -> [f32; 3] {
    let l = &scene.light;
    let diffuse = (-n.dot(l.dir)).max(0.0);
    let k = l.gain * (l.ambient + (1.0 - l.ambient) * diffuse);
    std::array::from_fn(|c| (albedo[c] * k * l.tint[c]).clamp(0.0, 1.0) as f32)
}

/// The unit world ray of pixel (u, v) and the factor turning its parameter into camera-z depth.
pub fn pixel_ray(scene: &Scene, r: &DMat3, u: usize, v: usize) -> (DVec3, f64) {
    let dc = DVec3::new(
        (u as f64 - scene.w as f64 / 2.0) / scene.focal,
        (v as f64 - scene.h as f64 / 2.0) / scene.focal,
        1.0,
    );
    let len = dc.length();
    (*r * (dc / len), 1.0 / len)
}

/// Renders frame k: the room and, if `people`, the true bodies.
pub fn render(scene: &Scene, k: usize, people: bool) -> View {
    let (r, c) = scene.camera(k);
    let bodies = if people { scene.bodies(k) } else { Vec::new() };
    let bs = bounds(&bodies);
    let n = scene.w * scene.h;
    let mut view = View {
        depth: vec![0.0; n],
        color: vec![0.0; 3 * n],
        person: vec![0; n],
    };
    for v in 0..scene.h {
        for u in 0..scene.w {
            let (rd, to_z) = pixel_ray(scene, &r, u, v);
            let (tr, s, nr, (a, b)) = hit_room(scene, c, rd);
            let i = v * scene.w + u;
            let (t, col) = match hit_bodies(c, rd, &bodies, &bs) {
                Some((tb, nb, ci)) if tb < tr => {
                    view.person[i] = bodies[ci].person + 1;
                    (tb, shade(scene, bodies[ci].color, nb))
                }
                _ => (tr, shade(scene, scene.room.surfaces[s].color(a, b), nr)),
            };
            view.depth[i] = (t * to_z) as f32;
            view.color[3 * i..3 * i + 3].copy_from_slice(&col);
        }
    }
    view
}

/// The camera-z depth of the fitted bodies of frame k alone (0 where no body is hit).
pub fn render_smpl(scene: &Scene, k: usize) -> Vec<f32> {
    let (r, c) = scene.camera(k);
    let bodies = scene.smpl_bodies(k);
    let bs = bounds(&bodies);
    let mut out = vec![0.0; scene.w * scene.h];
    for v in 0..scene.h {
        for u in 0..scene.w {
            let (rd, to_z) = pixel_ray(scene, &r, u, v);
            if let Some((t, _, _)) = hit_bodies(c, rd, &bodies, &bs) {
                let (tr, ..) = hit_room(scene, c, rd);
                // a fitted body behind a wall is not seen either
                if t < tr {
                    out[v * scene.w + u] = (t * to_z) as f32;
                }
            }
        }
    }
    out
}
