//! The egocentric pinhole camera on the robot. Camera axes: forward (the robot's x pitched
//! by `pitch_rad`), right, up; pixel (u, v) with u to the right and v down, pixel centres at
//! integer + 0.5.

use crate::config::CameraConfig;
use humain_schema::geom::{v3, V3};

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub origin: V3,
    pub fwd: V3,
    pub right: V3,
    pub up: V3,
    /// Focal length in pixels (square pixels), principal point.
    pub f: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

/// Focal length in pixels for an image width and horizontal field of view.
pub fn focal_px(width: usize, hfov_deg: f32) -> f32 {
    (width as f32 * 0.5) / (hfov_deg.to_radians() * 0.5).tan()
}

impl Camera {
    /// The camera of a robot at ground position (x, y) with heading `yaw`.
    pub fn new(cfg: &CameraConfig, x: f32, y: f32, yaw: f32) -> Camera {
        let (sp, cp) = cfg.pitch_rad.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        let fwd = v3(cp * cy, cp * sy, sp);
        let left = v3(-sy, cy, 0.0);
        let up = fwd.cross(left);
        Camera {
            origin: v3(x, y, cfg.height_m),
            fwd,
            right: left * -1.0,
            up,
            f: focal_px(cfg.width, cfg.hfov_deg),
            cx: cfg.width as f32 * 0.5,
            cy: cfg.height as f32 * 0.5,
            width: cfg.width,
            height: cfg.height,
        }
    }

    /// Camera coordinates (right, up, depth) of a world point.
    pub fn to_cam(&self, p: V3) -> V3 {
        let d = p - self.origin;
        v3(d.dot(self.right), d.dot(self.up), d.dot(self.fwd))
    }

    /// Pixel coordinates and depth of a world point; None if behind the camera.
    pub fn project(&self, p: V3) -> Option<(f32, f32, f32)> {
        let c = self.to_cam(p);
        if c.z < 0.05 {
            return None;
        }
        Some((
            self.cx + self.f * c.x / c.z,
            self.cy - self.f * c.y / c.z,
            c.z,
        ))
    }

    /// The ray through pixel position (u, v): direction scaled so its forward part is 1, so
    /// the ray parameter t of a hit is its depth.
    pub fn ray(&self, u: f32, v: f32) -> V3 {
        self.fwd + self.right * ((u - self.cx) / self.f) + self.up * (-(v - self.cy) / self.f)
    }
}
