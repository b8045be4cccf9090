//! The scene description of the synthetic generator: a textured, lit box room, one to three
//! articulated capsule people walking and turning on its floor, and a moving camera (walk, pan or
//! orbit), all drawn from one seed. Everything is a pure function of the seed and the frame index,
//! so a frame can be rendered alone (the tests re-render frames with and without people).
//!
//! Axes are OpenCV's in a world frame whose y points down: the floor is the plane y = `floor_y`
//! (> 0), the ceiling y = `ceil_y` (< 0), the camera height is about 1.1–1.7 m above the floor.

use std::f64::consts::PI;

use glam::{DMat3, DVec3};
use huprior3r_core::Rng;

/// Frame rate of the timestamps (TUM files) and of the motion, frames per second.
pub const FPS: f64 = 10.0;

/// A standard normal draw (Box–Muller on two uniforms).
pub fn gauss(rng: &mut Rng) -> f64 {
    let u1 = rng.uniform_f64().max(1e-12);
    let u2 = rng.uniform_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

/// Uniform in [lo, hi), f64.
pub fn unif(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.uniform_f64()
}

/// The procedural pattern of a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// Squares of side `scale`.
    Checker,
    /// Bands of width `scale` at an angle.
    Stripes(f64),
    /// Two octaves of value noise of cell `scale` (hash key).
    Noise(u64),
    /// Planks of width `scale`, each with its own shade (hash key).
    Planks(u64),
}

/// A textured surface: a pattern mixing two colours, in surface coordinates (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// The pattern.
    pub pattern: Pattern,
    /// The two colours (linear, 0..1).
    pub colors: [[f64; 3]; 2],
    /// The pattern's length unit, metres.
    pub scale: f64,
}

fn hash2(key: u64, i: i64, j: i64) -> f64 {
    let mut r =
        Rng::new(key ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    r.uniform_f64()
}

fn value_noise(key: u64, x: f64, y: f64) -> f64 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (i, j) = (xi as i64, yi as i64);
    let a = hash2(key, i, j);
    let b = hash2(key, i + 1, j);
    let c = hash2(key, i, j + 1);
    let d = hash2(key, i + 1, j + 1);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

impl Surface {
    fn random(rng: &mut Rng) -> Surface {
        let base = [unif(rng, 0.25, 0.9), unif(rng, 0.25, 0.9), unif(rng, 0.25, 0.9)];
        let k = unif(rng, 0.35, 0.8);
        let other = [
            (base[0] * k + unif(rng, -0.1, 0.1)).clamp(0.05, 1.0),
            (base[1] * k + unif(rng, -0.1, 0.1)).clamp(0.05, 1.0),
            (base[2] * k + unif(rng, -0.1, 0.1)).clamp(0.05, 1.0),
        ];
        let pattern = match rng.below(4) {
            0 => Pattern::Checker,
            1 => Pattern::Stripes(unif(rng, 0.0, PI)),
            2 => Pattern::Noise(rng.next_u64()),
            _ => Pattern::Planks(rng.next_u64()),
        };
        Surface {
            pattern,
            colors: [base, other],
            scale: unif(rng, 0.15, 0.6),
        }
    }

    /// The colour at surface coordinates (a, b), metres.
    pub fn color(&self, a: f64, b: f64) -> [f64; 3] {
        let (x, y) = (a / self.scale, b / self.scale);
        let m = match self.pattern {
            Pattern::Checker => ((x.floor() as i64 + y.floor() as i64).rem_euclid(2)) as f64,
            Pattern::Stripes(ang) => {
                let s = x * ang.cos() + y * ang.sin();
                0.5 + 0.5 * (2.0 * PI * s).sin().signum() * 0.8
            }
            Pattern::Noise(key) => 0.65 * value_noise(key, x, y) + 0.35 * value_noise(key ^ 1, 3.1 * x, 3.1 * y),
            Pattern::Planks(key) => {
                let i = x.floor() as i64;
                let seam = if x - x.floor() < 0.06 { 0.0 } else { 1.0 };
                seam * (0.3 + 0.7 * hash2(key, i, (y / 4.0).floor() as i64))
                    + 0.15 * value_noise(key ^ 7, 0.5 * x, 8.0 * y)
            }
        };
        let m = m.clamp(0.0, 1.0);
        let [c0, c1] = self.colors;
        [
            c1[0] + (c0[0] - c1[0]) * m,
            c1[1] + (c0[1] - c1[1]) * m,
            c1[2] + (c0[2] - c1[2]) * m,
        ]
    }
}

/// The room: the inside of an axis-aligned box.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// The side walls are x = ±half_w.
    pub half_w: f64,
    /// Front and back walls, z0 < z1.
    pub z0: f64,
    /// The back wall.
    pub z1: f64,
    /// The floor plane (y down, > 0).
    pub floor_y: f64,
    /// The ceiling plane (< 0).
    pub ceil_y: f64,
    /// Surfaces: −x, +x, ceiling (−y), floor (+y), front (−z), back (+z).
    pub surfaces: [Surface; 6],
}

/// The light: ambient plus one directional source, tinted.
#[derive(Debug, Clone, PartialEq)]
pub struct Light {
    /// The direction the light travels (unit).
    pub dir: DVec3,
    /// The ambient share, 0..1.
    pub ambient: f64,
    /// Overall exposure.
    pub gain: f64,
    /// Per-channel tint.
    pub tint: [f64; 3],
}

/// One body part: a segment swept by a sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// Segment start.
    pub a: DVec3,
    /// Segment end (= `a` for a sphere).
    pub b: DVec3,
    /// Radius, metres.
    pub r: f64,
    /// Colour (linear, 0..1).
    pub color: [f64; 3],
    /// Which person (0-based).
    pub person: u8,
}

/// A person: where and how it walks, its size and clothes.
#[derive(Debug, Clone, PartialEq)]
pub struct Person {
    /// Floor position (x, z) at t = 0.
    pub start: (f64, f64),
    /// Heading at t = 0 (radians; 0 walks along +z).
    pub heading: f64,
    /// Walking speed, m/s (0: standing and turning).
    pub speed: f64,
    /// Turning rate, rad/s.
    pub turn: f64,
    /// Height, metres.
    pub height: f64,
    /// Width factor of the torso and limbs.
    pub girth: f64,
    /// Gait phase at t = 0.
    pub phase: f64,
    /// Shirt, trousers, skin.
    pub colors: [[f64; 3]; 3],
}

/// The heading-rotated walking frame of a person: forward and right unit vectors on the floor.
fn frame(heading: f64) -> (DVec3, DVec3) {
    let f = DVec3::new(heading.sin(), 0.0, heading.cos());
    // right = forward × up with up = −y (y points down)
    let r = DVec3::new(heading.cos(), 0.0, -heading.sin());
    (f, r)
}

impl Person {
    /// Floor position and heading at time t (the closed-form integral of a constant turn).
    pub fn place(&self, t: f64) -> (f64, f64, f64) {
        let th = self.heading + self.turn * t;
        let (x0, z0) = self.start;
        if self.turn.abs() < 1e-6 {
            return (x0 + self.speed * t * th.sin(), z0 + self.speed * t * th.cos(), th);
        }
        let k = self.speed / self.turn;
        (
            x0 + k * (self.heading.cos() - th.cos()),
            z0 + k * (th.sin() - self.heading.sin()),
            th,
        )
    }

    /// The body parts at time t, standing on the floor plane y = `floor_y`.
    pub fn capsules(&self, t: f64, floor_y: f64, id: u8) -> Vec<Capsule> {
        let (x, z, th) = self.place(t);
        let (fwd, right) = frame(th);
        let up = DVec3::new(0.0, -1.0, 0.0);
        let h = self.height;
        let g = self.girth;
        let stride = 0.75 * h;
        let walking = self.speed > 0.05;
        let phi = self.phase
            + if walking {
                2.0 * PI * self.speed * t / stride
            } else {
                0.0
            };
        let amp = if walking {
            (0.25 + 0.35 * self.speed).min(0.55)
        } else {
            0.05
        };
        let swing = amp * phi.sin();
        let ground = DVec3::new(x, floor_y, z);
        let bob = if walking { 0.01 * h * (2.0 * phi).cos() } else { 0.0 };
        let hip = ground + up * (0.53 * h + bob);
        let neck = ground + up * (0.82 * h + bob);
        let [shirt, trousers, skin] = self.colors;
        let mut v = Vec::with_capacity(14);
        let mut push = |a: DVec3, b: DVec3, r: f64, color: [f64; 3]| {
            v.push(Capsule {
                a,
                b,
                r,
                color,
                person: id,
            })
        };
        // torso: two capsules side by side for a flat chest
        for s in [-1.0, 1.0] {
            let o = right * (s * 0.045 * h * g);
            push(
                hip + up * (0.05 * h) + o,
                neck - up * (0.04 * h) + o,
                0.075 * h * g,
                shirt,
            );
        }
        push(neck - up * (0.02 * h), neck + up * (0.05 * h), 0.035 * h * g, skin);
        push(neck + up * (0.11 * h), neck + up * (0.11 * h), 0.068 * h, skin);
        // legs: thigh swings about the hip's right axis, the knee bends on the back swing
        let down = -up;
        for (s, sw) in [(-1.0, swing), (1.0, -swing)] {
            let hj = hip + right * (s * 0.055 * h * g);
            let thigh = down * sw.cos() + fwd * sw.sin();
            let knee = hj + thigh * (0.25 * h);
            let bend = if walking {
                0.5 * amp * (1.0 - (phi + if s < 0.0 { 0.0 } else { PI }).cos())
            } else {
                0.0
            };
            let a2 = sw - bend;
            let shin = down * a2.cos() + fwd * a2.sin();
            let foot = knee + shin * (0.25 * h);
            push(hj, knee, 0.055 * h * g, trousers);
            push(knee, foot, 0.045 * h * g, trousers);
        }
        // arms swing opposite to the legs of their side
        for (s, sw) in [(-1.0, -0.8 * swing), (1.0, 0.8 * swing)] {
            let sh = neck - up * (0.03 * h) + right * (s * 0.2 * h * g);
            let out = right * (s * 0.08);
            let upper = (down * sw.cos() + fwd * sw.sin() + out).normalize();
            let elbow = sh + upper * (0.17 * h);
            let a2 = sw + 0.3;
            let fore = (down * a2.cos() + fwd * a2.sin() + out).normalize();
            let hand = elbow + fore * (0.16 * h);
            push(sh, elbow, 0.034 * h * g, shirt);
            push(elbow, hand, 0.03 * h * g, skin);
        }
        v
    }

    /// A slightly wrong copy, as a fitted body model is: size, width, position and gait phase off
    /// by a few percent / centimetres (the same offsets in every frame, like a fitting bias).
    pub fn perturbed(&self, rng: &mut Rng) -> Person {
        let mut p = self.clone();
        p.height *= 1.0 + 0.02 * gauss(rng);
        p.girth *= 1.0 + 0.05 * gauss(rng);
        p.start.0 += 0.02 * gauss(rng);
        p.start.1 += 0.02 * gauss(rng);
        p.heading += 0.04 * gauss(rng);
        p.phase += 0.07 * gauss(rng);
        p
    }
}

/// How the camera moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Translates along a line, looking roughly at the people.
    Walk,
    /// Stays (hand-held jitter) and turns.
    Pan,
    /// Circles the people, looking at them.
    Orbit,
}

impl Motion {
    /// The name written to scene.json.
    pub fn name(self) -> &'static str {
        match self {
            Motion::Walk => "walk",
            Motion::Pan => "pan",
            Motion::Orbit => "orbit",
        }
    }
}

/// The camera's path.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPath {
    /// Kind of motion.
    pub motion: Motion,
    /// Centre at t = 0.
    pub start: DVec3,
    /// Walk velocity (m/s).
    pub velocity: DVec3,
    /// The point it looks at (walk, orbit).
    pub target: DVec3,
    /// Pan: yaw at t = 0 and yaw rate (rad/s); orbit: angular speed (rad/s).
    pub yaw0: f64,
    /// Yaw or orbit rate, rad/s.
    pub rate: f64,
    /// Downward pitch, radians.
    pub pitch: f64,
    /// Roll, radians.
    pub roll: f64,
    /// Hand-held jitter amplitude, metres.
    pub jitter: f64,
}

/// Camera-to-world rotation (columns x right, y down, z forward) looking along `f`, then pitched
/// down by `pitch` and rolled by `roll`.
pub fn look_rotation(f: DVec3, pitch: f64, roll: f64) -> DMat3 {
    let z = f.normalize();
    let up = DVec3::new(0.0, -1.0, 0.0);
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    let base = DMat3::from_cols(x, y, z);
    base * DMat3::from_rotation_x(-pitch) * DMat3::from_rotation_z(roll)
}

impl CameraPath {
    /// Camera-to-world rotation and centre at time t.
    pub fn pose(&self, t: f64) -> (DMat3, DVec3) {
        let jit = DVec3::new(
            (1.7 * t + 0.3).sin() + 0.5 * (4.1 * t).sin(),
            (2.3 * t + 1.1).sin() + 0.5 * (3.7 * t).cos(),
            (1.3 * t + 2.0).sin(),
        ) * self.jitter;
        match self.motion {
            Motion::Walk => {
                let c = self.start + self.velocity * t + jit;
                // the gaze drifts a little around the target as the camera passes
                let look = self.target + DVec3::new(0.3 * (0.5 * t).sin(), 0.0, 0.0) - c;
                (look_rotation(look, self.pitch, self.roll), c)
            }
            Motion::Pan => {
                let yaw = self.yaw0 + self.rate * t;
                let look = DVec3::new(yaw.sin(), 0.0, yaw.cos());
                (look_rotation(look, self.pitch, self.roll), self.start + jit)
            }
            Motion::Orbit => {
                let rel = self.start - self.target;
                let ang = self.rate * t;
                let (s, co) = ang.sin_cos();
                let rel = DVec3::new(co * rel.x + s * rel.z, rel.y, -s * rel.x + co * rel.z);
                let c = self.target + rel + jit;
                (look_rotation(self.target - c, self.pitch, self.roll), c)
            }
        }
    }
}

/// A whole synthetic scene: what is rendered for frame k at time k / FPS.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The scene's own seed.
    pub seed: u64,
    /// Image width, pixels.
    pub w: usize,
    /// Image height, pixels.
    pub h: usize,
    /// Number of frames.
    pub frames: usize,
    /// Focal length, pixels (fx = fy; the principal point is (w/2, h/2)).
    pub focal: f64,
    /// The room.
    pub room: Room,
    /// The light.
    pub light: Light,
    /// The people.
    pub people: Vec<Person>,
    /// The fitted-body copies the SMPL depth is rendered from.
    pub smpl_people: Vec<Person>,
    /// The camera path.
    pub camera: CameraPath,
    /// Whether the people were placed far away (small in frame).
    pub far: bool,
    /// Seed of the per-frame corruptions (mono / SMPL noise, image noise).
    pub noise_seed: u64,
}

/// A floor point is usable when it lies this far inside the walls.
const MARGIN: f64 = 0.5;

impl Scene {
    /// The scene of `seed`, `frames` frames of `w × h` pixels.
    pub fn generate(seed: u64, w: usize, h: usize, frames: usize) -> Scene {
        let mut rng = Rng::new(seed);
        let far = rng.uniform_f64() < 0.35;
        let half_w = unif(&mut rng, 2.0, 4.0);
        let depth = if far {
            unif(&mut rng, 8.0, 11.0)
        } else {
            unif(&mut rng, 5.0, 8.0)
        };
        let cam_h = unif(&mut rng, 1.1, 1.7);
        let room_h = unif(&mut rng, 2.5, 3.4);
        let room = Room {
            half_w,
            z0: 0.0,
            z1: depth,
            floor_y: cam_h,
            ceil_y: cam_h - room_h,
            surfaces: std::array::from_fn(|_| Surface::random(&mut rng)),
        };
        let light = Light {
            dir: DVec3::new(
                unif(&mut rng, -0.6, 0.6),
                unif(&mut rng, 0.4, 1.0),
                unif(&mut rng, -0.5, 0.8),
            )
            .normalize(),
            ambient: unif(&mut rng, 0.3, 0.6),
            gain: unif(&mut rng, 0.75, 1.15),
            tint: [
                unif(&mut rng, 0.85, 1.0),
                unif(&mut rng, 0.85, 1.0),
                unif(&mut rng, 0.8, 1.0),
            ],
        };
        let focal = w as f64 * unif(&mut rng, 0.75, 1.1);
        let duration = frames.max(1) as f64 / FPS;
        let cam0 = DVec3::new(unif(&mut rng, -0.4, 0.4) * half_w, 0.0, unif(&mut rng, 0.6, 1.2));
        let n_people = 1 + rng.below(3);
        let mut people = Vec::new();
        for _ in 0..n_people {
            // a few tries for a walk that stays inside the room
            let mut best = None;
            for _ in 0..20 {
                let dist = if far {
                    unif(&mut rng, 5.0, 8.5)
                } else {
                    unif(&mut rng, 1.8, 4.5)
                };
                let ang = unif(&mut rng, -0.4, 0.4);
                let start = (cam0.x + dist * ang.sin(), cam0.z + dist * ang.cos());
                let standing = rng.uniform_f64() < 0.2;
                let p = Person {
                    start,
                    heading: unif(&mut rng, -PI, PI),
                    speed: if standing { 0.0 } else { unif(&mut rng, 0.4, 1.3) },
                    turn: unif(&mut rng, -0.6, 0.6),
                    height: if rng.uniform_f64() < 0.15 {
                        unif(&mut rng, 1.0, 1.4)
                    } else {
                        unif(&mut rng, 1.55, 1.92)
                    },
                    girth: unif(&mut rng, 0.85, 1.2),
                    phase: unif(&mut rng, 0.0, 2.0 * PI),
                    colors: [
                        [
                            unif(&mut rng, 0.1, 0.95),
                            unif(&mut rng, 0.1, 0.95),
                            unif(&mut rng, 0.1, 0.95),
                        ],
                        [
                            unif(&mut rng, 0.05, 0.6),
                            unif(&mut rng, 0.05, 0.6),
                            unif(&mut rng, 0.05, 0.7),
                        ],
                        {
                            let k = unif(&mut rng, 0.35, 1.0);
                            [0.95 * k, 0.72 * k, 0.58 * k]
                        },
                    ],
                };
                let inside = (0..=8).all(|i| {
                    let (x, z, _) = p.place(duration * i as f64 / 8.0);
                    x.abs() < half_w - MARGIN && z > room.z0 + 1.5 && z < room.z1 - MARGIN
                });
                if inside {
                    best = Some(p);
                    break;
                }
                best.get_or_insert(Person {
                    start: (
                        start.0.clamp(-half_w + MARGIN, half_w - MARGIN),
                        start.1.clamp(room.z0 + 1.5, room.z1 - MARGIN),
                    ),
                    speed: 0.0,
                    ..p
                });
            }
            people.push(best.expect("one candidate is always kept"));
        }
        let target = {
            let mut c = DVec3::ZERO;
            for p in &people {
                let (x, z, _) = p.place(duration / 2.0);
                c += DVec3::new(x, room.floor_y - 0.5 * p.height, z);
            }
            c / people.len() as f64
        };
        let motion = match rng.below(3) {
            0 => Motion::Walk,
            1 => Motion::Pan,
            _ => Motion::Orbit,
        };
        let speed = unif(&mut rng, 0.25, 0.6);
        let dir = unif(&mut rng, -PI, PI);
        let mut velocity = DVec3::new(dir.cos(), 0.0, 0.35 * dir.sin()) * speed;
        // keep a walking camera inside the room: reverse an axis that would leave it
        let end = cam0 + velocity * duration;
        if end.x.abs() > half_w - MARGIN {
            velocity.x = -velocity.x;
        }
        if end.z < room.z0 + 0.3 || end.z > target.z - 1.0 {
            velocity.z = -velocity.z;
        }
        let look = target - cam0;
        let camera = CameraPath {
            motion,
            start: cam0,
            velocity,
            target,
            yaw0: look.x.atan2(look.z) + unif(&mut rng, -0.25, 0.25),
            rate: match motion {
                Motion::Pan => unif(&mut rng, 0.12, 0.3) * if rng.uniform_f64() < 0.5 { -1.0 } else { 1.0 },
                _ => unif(&mut rng, 0.08, 0.22) * if rng.uniform_f64() < 0.5 { -1.0 } else { 1.0 },
            },
            pitch: unif(&mut rng, -0.05, 0.15),
            roll: unif(&mut rng, -0.04, 0.04),
            jitter: unif(&mut rng, 0.0, 0.015),
        };
        let smpl_people = people.iter().map(|p| p.perturbed(&mut rng)).collect();
        Scene {
            seed,
            w,
            h,
            frames,
            focal,
            room,
            light,
            people,
            smpl_people,
            camera,
            far,
            noise_seed: rng.next_u64(),
        }
    }

    /// Time of frame k, seconds.
    pub fn time(&self, k: usize) -> f64 {
        k as f64 / FPS
    }

    /// Camera-to-world rotation and centre of frame k, the centre kept inside the room.
    pub fn camera(&self, k: usize) -> (DMat3, DVec3) {
        let (r, c) = self.camera.pose(self.time(k));
        let r0 = &self.room;
        let c = DVec3::new(
            c.x.clamp(-r0.half_w + 0.2, r0.half_w - 0.2),
            c.y.clamp(r0.ceil_y + 0.2, r0.floor_y - 0.3),
            c.z.clamp(r0.z0 + 0.2, r0.z1 - 0.5),
        );
        (r, c)
    }

    /// The true bodies of frame k.
    pub fn bodies(&self, k: usize) -> Vec<Capsule> {
        let t = self.time(k);
        self.people
            .iter()
            .enumerate()
            .flat_map(|(i, p)| p.capsules(t, self.room.floor_y, i as u8))
            .collect()
    }

    /// The fitted (slightly wrong) bodies of frame k the SMPL depth shows.
    pub fn smpl_bodies(&self, k: usize) -> Vec<Capsule> {
        let t = self.time(k);
        self.smpl_people
            .iter()
            .enumerate()
            .flat_map(|(i, p)| p.capsules(t, self.room.floor_y, i as u8))
            .collect()
    }
}
