//! Layouts: open plaza, L-shaped corridor, intersection, doorway. Each is a set of floor
//! rectangles (their union is walkable), wall segments, boxes (planters, kiosks) and a
//! navigation graph whose nodes and edges keep clear of walls; pedestrians' routes and the
//! robot's route are walks on that graph.

use crate::config::{LayoutConfig, LayoutKind};
use humain_schema::geom::{closest_on_segment, segment_distance, v2, V2};
use humain_schema::rng::Rng;

#[derive(Clone, Copy, Debug)]
pub struct Rect {
    pub min: V2,
    pub max: V2,
}

impl Rect {
    pub fn new(x0: f32, y0: f32, x1: f32, y1: f32) -> Rect {
        Rect {
            min: v2(x0.min(x1), y0.min(y1)),
            max: v2(x0.max(x1), y0.max(y1)),
        }
    }
    pub fn contains(&self, p: V2, margin: f32) -> bool {
        p.x >= self.min.x + margin
            && p.x <= self.max.x - margin
            && p.y >= self.min.y + margin
            && p.y <= self.max.y - margin
    }
    pub fn corners(&self) -> [V2; 4] {
        [
            self.min,
            v2(self.max.x, self.min.y),
            self.max,
            v2(self.min.x, self.max.y),
        ]
    }
    pub fn area(&self) -> f32 {
        (self.max.x - self.min.x) * (self.max.y - self.min.y)
    }
}

/// A vertical wall from `a` to `b` (a box side is a wall too).
#[derive(Clone, Copy, Debug)]
pub struct Wall {
    pub a: V2,
    pub b: V2,
    pub height: f32,
    /// True for a side of a box (rendered in the box colour).
    pub is_box: bool,
}

#[derive(Clone, Debug)]
pub struct Layout {
    pub kind: LayoutKind,
    pub floor: Vec<Rect>,
    pub walls: Vec<Wall>,
    /// Boxes with their heights (the sides are also in `walls`).
    pub boxes: Vec<(Rect, f32)>,
    pub nodes: Vec<V2>,
    pub edges: Vec<Vec<usize>>,
}

impl Layout {
    pub fn floor_area(&self) -> f32 {
        self.floor.iter().map(|r| r.area()).sum::<f32>()
            - self.boxes.iter().map(|(b, _)| b.area()).sum::<f32>()
    }

    /// Inside the walkable floor, at least `margin` from the floor's edge where it is a
    /// wall (approximated by the distance to walls) and outside every box.
    pub fn walkable(&self, p: V2, margin: f32) -> bool {
        self.floor.iter().any(|r| r.contains(p, 0.0))
            && !self.boxes.iter().any(|(b, _)| b.contains(p, 0.0))
            && self.wall_distance(p) >= margin
    }

    /// Distance from p to the nearest wall, and the closest point on it.
    pub fn nearest_wall(&self, p: V2) -> (f32, V2) {
        let mut best = (f32::INFINITY, p);
        for w in &self.walls {
            let c = closest_on_segment(p, w.a, w.b);
            let d = (p - c).norm();
            if d < best.0 {
                best = (d, c);
            }
        }
        best
    }

    pub fn wall_distance(&self, p: V2) -> f32 {
        self.nearest_wall(p).0
    }

    /// Whether the straight segment a-b stays at least `margin` from every wall and inside.
    pub fn clear_line(&self, a: V2, b: V2, margin: f32) -> bool {
        if self
            .walls
            .iter()
            .any(|w| segment_distance(a, b, w.a, w.b) < margin)
        {
            return false;
        }
        let n = ((b - a).norm() / 0.5).ceil().max(1.0) as usize;
        (0..=n).all(|i| {
            let p = a + (b - a) * (i as f32 / n as f32);
            self.floor.iter().any(|r| r.contains(p, 0.0))
                && !self.boxes.iter().any(|(bx, _)| bx.contains(p, 0.0))
        })
    }

    /// Builds a layout of the given kind with random proportions from `cfg`.
    pub fn build(kind: LayoutKind, cfg: &LayoutConfig, rng: &mut Rng) -> Layout {
        let h = cfg.wall_height_m;
        let r = |rng: &mut Rng, a: [f32; 2]| rng.range(a[0], a[1]);
        let mut extra_nodes = Vec::new();
        let (floor, mut walls, open_areas) = match kind {
            LayoutKind::Plaza => {
                let w = r(rng, cfg.plaza_size_m);
                let d = r(rng, cfg.plaza_size_m);
                let f = Rect::new(0.0, 0.0, w, d);
                (vec![f], polygon_walls(&f.corners(), h), vec![f])
            }
            LayoutKind::Corridor => {
                // An L: a leg along +x, then a leg along +y at its far end.
                let w = r(rng, cfg.corridor_width_m);
                let l1 = r(rng, cfg.corridor_length_m);
                let l2 = r(rng, cfg.corridor_length_m);
                let a = Rect::new(0.0, 0.0, l1, w);
                let b = Rect::new(l1 - w, 0.0, l1, l2);
                let poly = [
                    v2(0.0, 0.0),
                    v2(l1, 0.0),
                    v2(l1, l2),
                    v2(l1 - w, l2),
                    v2(l1 - w, w),
                    v2(0.0, w),
                ];
                for i in 0..=((l1 - w) / 2.0) as usize {
                    extra_nodes.push(v2(1.0 + 2.0 * i as f32, w * 0.5));
                }
                for i in 0..=((l2 - w) / 2.0) as usize {
                    extra_nodes.push(v2(l1 - w * 0.5, w + 1.0 + 2.0 * i as f32));
                }
                (vec![a, b], polygon_walls(&poly, h), vec![])
            }
            LayoutKind::Intersection => {
                let w = r(rng, cfg.intersection_width_m);
                let arm = r(rng, cfg.corridor_length_m) * 0.6;
                let (c0, c1) = (arm, arm + w);
                let total = 2.0 * arm + w;
                let hor = Rect::new(0.0, c0, total, c1);
                let ver = Rect::new(c0, 0.0, c1, total);
                let poly = [
                    v2(0.0, c0),
                    v2(c0, c0),
                    v2(c0, 0.0),
                    v2(c1, 0.0),
                    v2(c1, c0),
                    v2(total, c0),
                    v2(total, c1),
                    v2(c1, c1),
                    v2(c1, total),
                    v2(c0, total),
                    v2(c0, c1),
                    v2(0.0, c1),
                ];
                let mid = (c0 + c1) * 0.5;
                for i in 0..=(total / 2.0) as usize {
                    let s = 1.0 + 2.0 * i as f32;
                    if s < total - 0.5 {
                        extra_nodes.push(v2(s, mid));
                        extra_nodes.push(v2(mid, s));
                    }
                }
                (vec![hor, ver], polygon_walls(&poly, h), vec![])
            }
            LayoutKind::Doorway => {
                let s = r(rng, cfg.room_size_m);
                let dw = r(rng, cfg.door_width_m);
                let dy = rng.range(1.0 + dw * 0.5, s - 1.0 - dw * 0.5);
                let a = Rect::new(0.0, 0.0, s, s);
                let b = Rect::new(s, 0.0, 2.0 * s, s);
                let outer = Rect::new(0.0, 0.0, 2.0 * s, s);
                let mut walls = polygon_walls(&outer.corners(), h);
                // The dividing wall (0.2 m thick), with a door gap.
                for (y0, y1) in [(0.0, dy - dw * 0.5), (dy + dw * 0.5, s)] {
                    let r = Rect::new(s - 0.1, y0, s + 0.1, y1);
                    walls.extend(polygon_walls(&r.corners(), h));
                }
                for k in -2..=2 {
                    extra_nodes.push(v2(s + k as f32 * 1.2, dy));
                }
                (vec![a, b], walls, vec![a, b])
            }
        };
        // Interior walls of the doorway are solid rectangles: exclude them from the floor by
        // treating them as boxes (zero-height boxes are not drawn separately).
        let mut boxes: Vec<(Rect, f32)> = Vec::new();
        if kind == LayoutKind::Doorway {
            // Represent the dividing wall's two pieces as boxes too, so points inside are not
            // walkable; their sides are already walls.
            let s = floor[0].max.x;
            for w in walls.chunks(4).skip(1) {
                let xs: Vec<f32> = w.iter().map(|w| w.a.x).collect();
                let ys: Vec<f32> = w.iter().map(|w| w.a.y).collect();
                let r = Rect::new(
                    xs.iter().cloned().fold(f32::INFINITY, f32::min),
                    ys.iter().cloned().fold(f32::INFINITY, f32::min),
                    xs.iter().cloned().fold(f32::NEG_INFINITY, f32::max),
                    ys.iter().cloned().fold(f32::NEG_INFINITY, f32::max),
                );
                if (r.min.x - (s - 0.1)).abs() < 1e-3 {
                    boxes.push((r, 0.0));
                }
            }
        }
        // Boxes in open areas, kept 2 m apart and away from the walls.
        let n_boxes = if open_areas.is_empty() {
            0
        } else {
            cfg.boxes[0] + rng.below(cfg.boxes[1].saturating_sub(cfg.boxes[0]) + 1)
        };
        let mut placed: Vec<Rect> = Vec::new();
        for _ in 0..n_boxes {
            for _attempt in 0..20 {
                let area = open_areas[rng.below(open_areas.len())];
                let (bw, bd) = (rng.range(0.8, 2.6), rng.range(0.8, 2.6));
                let x = rng.range(
                    area.min.x + 2.0,
                    (area.max.x - 2.0 - bw).max(area.min.x + 2.0),
                );
                let y = rng.range(
                    area.min.y + 2.0,
                    (area.max.y - 2.0 - bd).max(area.min.y + 2.0),
                );
                let b = Rect::new(x, y, x + bw, y + bd);
                let grown = Rect::new(b.min.x - 2.0, b.min.y - 2.0, b.max.x + 2.0, b.max.y + 2.0);
                if placed.iter().any(|p| overlaps(p, &grown))
                    || boxes.iter().any(|(p, _)| overlaps(p, &grown))
                {
                    continue;
                }
                let bh = rng.range(0.7, 1.6);
                let mut sides = polygon_walls(&b.corners(), bh);
                for s in sides.iter_mut() {
                    s.is_box = true;
                }
                walls.extend(sides);
                boxes.push((b, bh));
                placed.push(b);
                break;
            }
        }
        let mut layout = Layout {
            kind,
            floor,
            walls,
            boxes,
            nodes: Vec::new(),
            edges: Vec::new(),
        };
        layout.build_graph(&extra_nodes);
        layout
    }

    /// Navigation graph: a 2 m grid (offset randomly per layout would change the bytes of
    /// every episode; a fixed grid is simpler) plus layout-specific nodes (corridor centre
    /// lines, the door), connected when the straight line between them keeps clear.
    fn build_graph(&mut self, extra: &[V2]) {
        let (mut x0, mut y0, mut x1, mut y1) = (f32::INFINITY, f32::INFINITY, f32::MIN, f32::MIN);
        for r in &self.floor {
            x0 = x0.min(r.min.x);
            y0 = y0.min(r.min.y);
            x1 = x1.max(r.max.x);
            y1 = y1.max(r.max.y);
        }
        let step = 2.0;
        let mut nodes: Vec<V2> = Vec::new();
        let mut y = y0 + 1.0;
        while y < y1 {
            let mut x = x0 + 1.0;
            while x < x1 {
                let p = v2(x, y);
                if self.walkable(p, 0.8) {
                    nodes.push(p);
                }
                x += step;
            }
            y += step;
        }
        for &p in extra {
            if self.walkable(p, 0.55) && !nodes.iter().any(|q| (*q - p).norm() < 0.9) {
                nodes.push(p);
            }
        }
        let n = nodes.len();
        let mut edges = vec![Vec::new(); n];
        for i in 0..n {
            for j in (i + 1)..n {
                let d = (nodes[i] - nodes[j]).norm();
                if d < 3.0 && self.clear_line(nodes[i], nodes[j], 0.45) {
                    edges[i].push(j);
                    edges[j].push(i);
                }
            }
        }
        self.nodes = nodes;
        self.edges = edges;
    }

    /// Shortest path on the graph (Dijkstra) with per-edge random weight jitter so that
    /// equal routes vary; returns node indices, empty if unreachable.
    pub fn shortest_path(&self, from: usize, to: usize, rng: &mut Rng) -> Vec<usize> {
        let n = self.nodes.len();
        let jitter: Vec<f32> = (0..n).map(|_| rng.range(0.0, 0.3)).collect();
        let mut dist = vec![f32::INFINITY; n];
        let mut prev = vec![usize::MAX; n];
        let mut done = vec![false; n];
        dist[from] = 0.0;
        for _ in 0..n {
            let mut u = usize::MAX;
            let mut best = f32::INFINITY;
            for i in 0..n {
                if !done[i] && dist[i] < best {
                    best = dist[i];
                    u = i;
                }
            }
            if u == usize::MAX || u == to {
                break;
            }
            done[u] = true;
            for &v in &self.edges[u] {
                let w = (self.nodes[u] - self.nodes[v]).norm() * (1.0 + jitter[v]);
                if dist[u] + w < dist[v] {
                    dist[v] = dist[u] + w;
                    prev[v] = u;
                }
            }
        }
        if !dist[to].is_finite() {
            return Vec::new();
        }
        let mut path = vec![to];
        let mut c = to;
        while c != from {
            c = prev[c];
            path.push(c);
        }
        path.reverse();
        path
    }

    /// Removes intermediate nodes of a path where the straight line stays clear.
    pub fn simplify(&self, pts: &[V2], margin: f32) -> Vec<V2> {
        if pts.len() < 3 {
            return pts.to_vec();
        }
        let mut out = vec![pts[0]];
        let mut i = 0;
        while i < pts.len() - 1 {
            let mut j = pts.len() - 1;
            while j > i + 1 && !self.clear_line(pts[i], pts[j], margin) {
                j -= 1;
            }
            out.push(pts[j]);
            i = j;
        }
        out
    }
}

fn overlaps(a: &Rect, b: &Rect) -> bool {
    a.min.x < b.max.x && b.min.x < a.max.x && a.min.y < b.max.y && b.min.y < a.max.y
}

/// The walls along a closed polygon.
fn polygon_walls(pts: &[V2], height: f32) -> Vec<Wall> {
    (0..pts.len())
        .map(|i| Wall {
            a: pts[i],
            b: pts[(i + 1) % pts.len()],
            height,
            is_box: false,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LayoutConfig;

    #[test]
    fn layouts_have_connected_walkable_graphs() {
        for kind in [
            LayoutKind::Plaza,
            LayoutKind::Corridor,
            LayoutKind::Intersection,
            LayoutKind::Doorway,
        ] {
            let mut rng = Rng::new(3);
            let l = Layout::build(kind, &LayoutConfig::default(), &mut rng);
            assert!(l.nodes.len() > 10, "{kind:?} has {} nodes", l.nodes.len());
            for &p in &l.nodes {
                assert!(l.walkable(p, 0.5), "{kind:?} node {p:?} not walkable");
            }
            // The two farthest-apart nodes are connected.
            let path = l.shortest_path(0, l.nodes.len() - 1, &mut rng);
            assert!(!path.is_empty(), "{kind:?}: graph not connected");
        }
    }
}
