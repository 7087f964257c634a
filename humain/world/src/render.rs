//! A small software renderer: every pixel is a ray from the camera. The ground (tiles that
//! show ego-motion), sky, walls and boxes are intersected analytically per pixel; people are
//! drawn from their skeletons as shaded capsules (limbs, torso) and a sphere head whose
//! facing is visible (face in skin colour, the rest hair), each primitive tested only over
//! its projected bounding box. A depth buffer gives correct occlusion, and an id buffer
//! records which person (if any) each pixel shows, so labels can be checked against images.

use crate::camera::Camera;
use crate::config::LookConfig;
use crate::gait::Pose;
use crate::layout::Layout;
use humain_schema::geom::{v2, v3, V2, V3};
use humain_schema::skeleton::kp;

/// Clothing and skin colours of one person.
#[derive(Clone, Copy, Debug)]
pub struct Outfit {
    pub shirt: [f32; 3],
    pub trousers: [f32; 3],
    pub skin: [f32; 3],
    pub hair: [f32; 3],
    pub shoes: [f32; 3],
    pub long_sleeves: bool,
}

const BASE_SHIRTS: [[u8; 3]; 12] = [
    [200, 40, 40],
    [40, 90, 190],
    [240, 200, 40],
    [40, 150, 70],
    [230, 230, 230],
    [30, 30, 35],
    [150, 60, 160],
    [240, 120, 30],
    [90, 170, 200],
    [170, 30, 80],
    [120, 120, 120],
    [200, 170, 130],
];
const BASE_TROUSERS: [[u8; 3]; 5] = [
    [40, 60, 110],
    [30, 30, 30],
    [150, 130, 95],
    [90, 90, 95],
    [70, 50, 40],
];
const OOD_SHIRTS: [[u8; 3]; 8] = [
    [255, 140, 200],
    [120, 255, 160],
    [255, 255, 150],
    [150, 200, 255],
    [255, 90, 0],
    [0, 200, 200],
    [190, 150, 255],
    [255, 60, 120],
];
const OOD_TROUSERS: [[u8; 3]; 4] = [
    [200, 200, 210],
    [110, 40, 40],
    [40, 110, 60],
    [230, 210, 170],
];
const SKINS: [[u8; 3]; 5] = [
    [245, 210, 180],
    [225, 180, 140],
    [190, 140, 100],
    [140, 95, 65],
    [95, 65, 45],
];
const HAIRS: [[u8; 3]; 5] = [
    [30, 22, 18],
    [70, 45, 25],
    [150, 110, 60],
    [200, 180, 120],
    [150, 150, 150],
];

fn c(x: [u8; 3]) -> [f32; 3] {
    [x[0] as f32, x[1] as f32, x[2] as f32]
}

impl Outfit {
    /// The outfit encoded by a person's `look` bits in a palette ("base" or "ood").
    pub fn from_look(look: u32, palette: &str) -> Outfit {
        let pick = |shift: u32, n: usize| ((look >> shift) as usize) % n;
        let (shirt, trousers) = if palette == "ood" {
            (OOD_SHIRTS[pick(0, 8)], OOD_TROUSERS[pick(4, 4)])
        } else {
            (BASE_SHIRTS[pick(0, 12)], BASE_TROUSERS[pick(4, 5)])
        };
        let hair_i = pick(12, 5);
        Outfit {
            shirt: c(shirt),
            trousers: c(trousers),
            skin: c(SKINS[pick(8, 5)]),
            hair: c(HAIRS[hair_i]),
            shoes: c([35, 30, 30]),
            long_sleeves: (look >> 16) & 1 == 1,
        }
    }
}

/// A person to draw: pose, outfit and id (stored as id + 1 in the id buffer).
pub struct Figure<'a> {
    pub id: u16,
    pub pose: &'a Pose,
    pub outfit: Outfit,
}

/// A rendered frame.
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// H x W x 3, row-major.
    pub rgb: Vec<u8>,
    /// Supersampling factor s: `ids` and `depth` are (s H) x (s W), one entry per ray.
    pub ss: usize,
    /// sH x sW: 0 = background, k + 1 = person with id k.
    pub ids: Vec<u16>,
    /// sH x sW depth along the camera axis (m); infinity for sky.
    pub depth: Vec<f32>,
}

impl Frame {
    fn sub_index(&self, u: f32, v: f32) -> Option<usize> {
        let (x, y) = ((u * self.ss as f32).floor(), (v * self.ss as f32).floor());
        let (w, h) = (self.width * self.ss, self.height * self.ss);
        if x < 0.0 || y < 0.0 || x as usize >= w || y as usize >= h {
            return None;
        }
        Some(y as usize * w + x as usize)
    }
    /// The id (0 = none, k + 1 = person k) of the ray through image point (u, v) in pixels.
    pub fn id_at(&self, u: f32, v: f32) -> Option<u16> {
        self.sub_index(u, v).map(|i| self.ids[i])
    }
    /// The depth of the ray through image point (u, v).
    pub fn depth_at(&self, u: f32, v: f32) -> Option<f32> {
        self.sub_index(u, v).map(|i| self.depth[i])
    }
}

const LIGHT: V3 = V3 {
    x: 0.35,
    y: -0.45,
    z: 0.82,
};

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn hash2(x: i32, y: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343) ^ (y as u32).wrapping_mul(0xD816_3841);
    h ^= h >> 13;
    h = h.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 16;
    (h & 0xFFFF) as f32 / 65535.0
}

struct Static<'a> {
    layout: &'a Layout,
    /// Walls not entirely behind the camera (culled once per frame).
    walls: Vec<crate::layout::Wall>,
    look: &'a LookConfig,
    ga: [f32; 3],
    gb: [f32; 3],
    sky_top: [f32; 3],
    sky_h: [f32; 3],
    wall: [f32; 3],
    boxc: [f32; 3],
}

impl Static<'_> {
    /// Colour and depth of the static world along a ray.
    fn shade(&self, o: V3, d: V3) -> ([f32; 3], f32) {
        let mut best_t = f32::INFINITY;
        let horizon = d.z / (d.x * d.x + d.y * d.y).sqrt().max(1e-6);
        let mut col = mix(self.sky_h, self.sky_top, horizon.clamp(0.0, 1.0).sqrt());
        if d.z < -1e-5 {
            let t = -o.z / d.z;
            let p = o + d * t;
            let tile = self.look.tile_m;
            let (u, v) = (p.x / tile, p.y / tile);
            let (iu, iv) = (u.floor() as i32, v.floor() as i32);
            let (fu, fv) = (u - iu as f32, v - iv as f32);
            let base = if (iu + iv) & 1 == 0 { self.ga } else { self.gb };
            let mut g = scale(base, 0.92 + 0.16 * hash2(iu, iv));
            // Grout lines, fading with distance (they alias far away).
            let fade = (1.0 - (t - 4.0) / 16.0).clamp(0.0, 1.0);
            if fu < 0.06 || fv < 0.06 {
                g = scale(g, 1.0 - 0.3 * fade);
            }
            let avg = mix(self.ga, self.gb, 0.5);
            g = mix(g, avg, ((t - 10.0) / 30.0).clamp(0.0, 0.7));
            g = mix(g, self.sky_h, ((t - 25.0) / 60.0).clamp(0.0, 0.6));
            col = g;
            best_t = t;
        }
        let o2 = v2(o.x, o.y);
        let d2 = v2(d.x, d.y);
        for w in &self.walls {
            let e = w.b - w.a;
            let den = d2.cross(e);
            if den.abs() < 1e-9 {
                continue;
            }
            let ao = w.a - o2;
            let t = ao.cross(e) / den;
            if t <= 0.02 || t >= best_t {
                continue;
            }
            let s = ao.cross(d2) / den;
            if !(0.0..=1.0).contains(&s) {
                continue;
            }
            let z = o.z + d.z * t;
            if z < 0.0 || z > w.height {
                continue;
            }
            best_t = t;
            let n = e.perp().normalized();
            let lit = 0.72 + 0.28 * (n.x * LIGHT.x + n.y * LIGHT.y).abs() / 0.57;
            let along = s * e.norm();
            let base = if w.is_box { self.boxc } else { self.wall };
            let mut cc = scale(base, lit);
            let joint = if w.is_box { 0.6 } else { 1.5 };
            let band = if w.is_box { 0.3 } else { 0.5 };
            if along.rem_euclid(joint) < 0.05 || z.rem_euclid(band) < 0.04 {
                cc = scale(cc, 0.8);
            }
            // Darker near the floor (a skirting band) to ground the walls.
            if !w.is_box && z < 0.15 {
                cc = scale(cc, 0.6);
            }
            col = cc;
        }
        // Box tops.
        for (b, h) in &self.layout.boxes {
            if *h <= 0.0 || d.z.abs() < 1e-6 {
                continue;
            }
            let t = (h - o.z) / d.z;
            if t <= 0.02 || t >= best_t {
                continue;
            }
            let p = o + d * t;
            if b.contains(v2(p.x, p.y), 0.0) {
                best_t = t;
                col = scale(self.boxc, 1.1);
            }
        }
        (col, best_t)
    }
}

/// Ray-capsule intersection: the ray o + t d against the segment a-b swept by radius r.
/// Returns the nearest t > 0 and the surface normal.
fn hit_capsule(o: V3, d: V3, a: V3, b: V3, r: f32) -> Option<(f32, V3)> {
    let ba = b - a;
    let oa = o - a;
    let baba = ba.dot(ba);
    if baba < 1e-10 {
        return hit_sphere(o, d, a, r);
    }
    let bard = ba.dot(d);
    let baoa = ba.dot(oa);
    let rdoa = d.dot(oa);
    let oaoa = oa.dot(oa);
    let dd = d.dot(d);
    // Distance from the axis squared as a quadratic in t (components orthogonal to ba).
    let qa = baba * dd - bard * bard;
    let qb = baba * rdoa - baoa * bard;
    let qc = baba * oaoa - baoa * baoa - r * r * baba;
    let disc = qb * qb - qa * qc;
    if disc < 0.0 {
        return None;
    }
    if qa > 1e-12 {
        let t = (-qb - disc.sqrt()) / qa;
        let y = baoa + t * bard;
        if t > 0.0 && y > 0.0 && y < baba {
            let p = oa + d * t;
            let n = (p - ba * (y / baba)) * (1.0 / r);
            return Some((t, n));
        }
    }
    // Otherwise the first hit, if any, is on one of the end caps.
    match (hit_sphere(o, d, a, r), hit_sphere(o, d, b, r)) {
        (Some(x), Some(y)) => Some(if x.0 < y.0 { x } else { y }),
        (x, y) => x.or(y),
    }
}

fn hit_sphere(o: V3, d: V3, c: V3, r: f32) -> Option<(f32, V3)> {
    let oc = o - c;
    let dd = d.dot(d);
    let b = oc.dot(d);
    let cc = oc.dot(oc) - r * r;
    let h = b * b - dd * cc;
    if h < 0.0 {
        return None;
    }
    let t = (-b - h.sqrt()) / dd;
    if t <= 0.0 {
        return None;
    }
    let n = (oc + d * t) * (1.0 / r);
    Some((t, n))
}

enum Prim {
    Capsule {
        a: V3,
        b: V3,
        r: f32,
        col: [f32; 3],
    },
    Head {
        c: V3,
        r: f32,
        fwd: V2,
        skin: [f32; 3],
        hair: [f32; 3],
    },
}

fn figure_prims(f: &Figure) -> Vec<Prim> {
    let k = &f.pose.kp;
    let o = &f.outfit;
    let s = f.pose.head_radius / 0.11;
    let cap = |a: usize, b: usize, r: f32, col: [f32; 3]| Prim::Capsule {
        a: k[a],
        b: k[b],
        r: r * s,
        col,
    };
    use kp::*;
    let fore = if o.long_sleeves { o.shirt } else { o.skin };
    let mut v = vec![
        cap(PELVIS, CHEST, 0.15, o.shirt),
        cap(CHEST, NECK, 0.13, o.shirt),
        cap(L_SHOULDER, R_SHOULDER, 0.075, o.shirt),
        cap(L_HIP, R_HIP, 0.11, o.trousers),
        cap(L_HIP, L_KNEE, 0.075, o.trousers),
        cap(R_HIP, R_KNEE, 0.075, o.trousers),
        cap(L_KNEE, L_ANKLE, 0.058, o.trousers),
        cap(R_KNEE, R_ANKLE, 0.058, o.trousers),
        cap(L_HEEL, L_BIG_TOE, 0.045, o.shoes),
        cap(R_HEEL, R_BIG_TOE, 0.045, o.shoes),
        cap(L_SHOULDER, L_ELBOW, 0.052, o.shirt),
        cap(R_SHOULDER, R_ELBOW, 0.052, o.shirt),
        cap(L_ELBOW, L_WRIST, 0.043, fore),
        cap(R_ELBOW, R_WRIST, 0.043, fore),
        cap(L_WRIST, L_HAND, 0.04, o.skin),
        cap(R_WRIST, R_HAND, 0.04, o.skin),
    ];
    v.push(Prim::Capsule {
        a: k[NECK],
        b: f.pose.head_centre,
        r: 0.045 * s,
        col: o.skin,
    });
    v.push(Prim::Head {
        c: f.pose.head_centre,
        r: f.pose.head_radius,
        fwd: V2::from_angle(f.pose.head_yaw),
        skin: o.skin,
        hair: o.hair,
    });
    v
}

/// Renders one frame. With `look.supersample` the image is rendered at twice the size and
/// averaged 2x2 (the id and depth buffers keep every sample: see [`Frame::id_at`]).
pub fn render(cam: &Camera, layout: &Layout, look: &LookConfig, figures: &[Figure]) -> Frame {
    let ss = if look.supersample { 2 } else { 1 };
    let mut hi = *cam;
    hi.width = cam.width * ss;
    hi.height = cam.height * ss;
    hi.f = cam.f * ss as f32;
    hi.cx = cam.cx * ss as f32;
    hi.cy = cam.cy * ss as f32;
    let (w, h) = (hi.width, hi.height);
    let walls = layout
        .walls
        .iter()
        .filter(|w| {
            let a = hi.to_cam(v3(w.a.x, w.a.y, 0.0)).z;
            let b = hi.to_cam(v3(w.b.x, w.b.y, 0.0)).z;
            a > -0.5 || b > -0.5
        })
        .copied()
        .collect();
    let st = Static {
        layout,
        walls,
        look,
        ga: c(look.ground_a),
        gb: c(look.ground_b),
        sky_top: c(look.sky_top),
        sky_h: c(look.sky_horizon),
        wall: c(look.wall),
        boxc: c(look.box_color),
    };
    let mut col = vec![[0.0f32; 3]; w * h];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut ids = vec![0u16; w * h];
    // The static world is shaded once per output pixel (at its centre) and shared by the
    // pixel's samples; people, whose edges matter most, get every sample.
    for y in 0..cam.height {
        for x in 0..cam.width {
            let d = cam.ray(x as f32 + 0.5, y as f32 + 0.5);
            let (cc, t) = st.shade(cam.origin, d);
            for sy in 0..ss {
                for sx in 0..ss {
                    let i = (y * ss + sy) * w + x * ss + sx;
                    col[i] = cc;
                    depth[i] = t;
                }
            }
        }
    }
    let light = LIGHT.normalized();
    for f in figures {
        // Skip people far away or behind.
        let pc = hi.to_cam(f.pose.kp[kp::PELVIS]);
        if pc.z < -1.5 || pc.z > 45.0 {
            continue;
        }
        // Outside the field of view (a person fits in a 1.2 m sphere around the pelvis).
        let half_w = hi.width as f32 * 0.5 / hi.f;
        let half_h = hi.height as f32 * 0.5 / hi.f;
        let slack = 1.2 * (1.0 + half_w * half_w).sqrt();
        if pc.x.abs() > pc.z * half_w + slack
            || pc.y.abs() > pc.z * half_h + 1.2 * (1.0 + half_h * half_h).sqrt()
        {
            continue;
        }
        for (pi, mut prim) in figure_prims(f).into_iter().enumerate() {
            // Every primitive covers at least a fraction of a pixel (the torso 0.75 px, so the
            // pelvis pixel always shows its person), as a camera integrating over the pixel
            // area would show a distant person rather than lose them between pixel centres.
            let min_px = if pi == 0 { 0.75 } else { 0.5 };
            let (a, b, r) = match &mut prim {
                Prim::Capsule { a, b, r, .. } => {
                    let z = hi.to_cam((*a + *b) * 0.5).z.max(0.05);
                    *r = r.max(min_px * z / hi.f);
                    (*a, *b, *r)
                }
                Prim::Head { c, r, .. } => {
                    let z = hi.to_cam(*c).z.max(0.05);
                    *r = r.max(min_px * z / hi.f);
                    (*c, *c, *r)
                }
            };
            // Screen bounding box of the primitive.
            let (x0, x1, y0, y1) = match (hi.project(a), hi.project(b)) {
                (Some(pa), Some(pb)) if pa.2 > r + 0.05 && pb.2 > r + 0.05 => {
                    let zmin = pa.2.min(pb.2) - r;
                    let rp = hi.f * r / zmin.max(0.05) + 1.5;
                    (
                        pa.0.min(pb.0) - rp,
                        pa.0.max(pb.0) + rp,
                        pa.1.min(pb.1) - rp,
                        pa.1.max(pb.1) + rp,
                    )
                }
                _ => {
                    if hi.to_cam(a).z < -r && hi.to_cam(b).z < -r {
                        continue;
                    }
                    (0.0, w as f32, 0.0, h as f32)
                }
            };
            let xs = x0.floor().max(0.0) as usize;
            let xe = (x1.ceil().max(0.0) as usize).min(w);
            let ys = y0.floor().max(0.0) as usize;
            let ye = (y1.ceil().max(0.0) as usize).min(h);
            for y in ys..ye {
                for x in xs..xe {
                    let d = hi.ray(x as f32 + 0.5, y as f32 + 0.5);
                    let hit = match &prim {
                        Prim::Capsule { a, b, r, .. } => hit_capsule(hi.origin, d, *a, *b, *r),
                        Prim::Head { c, r, .. } => hit_sphere(hi.origin, d, *c, *r),
                    };
                    let Some((t, n)) = hit else { continue };
                    let i = y * w + x;
                    if t >= depth[i] {
                        continue;
                    }
                    let lit = 0.42 + 0.58 * n.dot(light).max(0.0);
                    let base = match &prim {
                        Prim::Capsule { col, .. } => *col,
                        Prim::Head {
                            fwd, skin, hair, ..
                        } => {
                            let facing = n.x * fwd.x + n.y * fwd.y;
                            if facing > 0.2 && n.z < 0.55 && n.z > -0.8 {
                                // Eyes: two dark spots on the face.
                                let side = n.x * -fwd.y + n.y * fwd.x;
                                if facing > 0.75
                                    && n.z > 0.0
                                    && n.z < 0.3
                                    && side.abs() > 0.15
                                    && side.abs() < 0.45
                                {
                                    [40.0, 30.0, 30.0]
                                } else {
                                    *skin
                                }
                            } else {
                                *hair
                            }
                        }
                    };
                    depth[i] = t;
                    ids[i] = f.id + 1;
                    col[i] = scale(base, lit);
                }
            }
        }
    }
    // Resolve to the output size.
    let (ow, oh) = (cam.width, cam.height);
    let mut rgb = vec![0u8; ow * oh * 3];
    for y in 0..oh {
        for x in 0..ow {
            let mut acc = [0.0f32; 3];
            for sy in 0..ss {
                for sx in 0..ss {
                    let cc = col[(y * ss + sy) * w + x * ss + sx];
                    acc[0] += cc[0];
                    acc[1] += cc[1];
                    acc[2] += cc[2];
                }
            }
            let n = (ss * ss) as f32;
            let o = (y * ow + x) * 3;
            for ch in 0..3 {
                rgb[o + ch] = (acc[ch] / n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Frame {
        width: ow,
        height: oh,
        rgb,
        ss,
        ids,
        depth,
    }
}
