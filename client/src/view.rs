//! The camera and what it wants: a split is wanted when the viewer is
//! closer than its split distance (DESIGN §5: closer than that its step
//! subtends more than a just-noticeable angle) and its region can be in the
//! view cone. Units: object units and degrees.

#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub eye: [f64; 3],
    pub target: [f64; 3],
    /// Full vertical field of view, degrees.
    pub fov_deg: f64,
    /// Viewport in pixels (the cone covers the wider side).
    pub viewport: (u32, u32),
}

impl Camera {
    fn axis(&self) -> [f64; 3] {
        let d = [0, 1, 2].map(|k| self.target[k] - self.eye[k]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-300);
        d.map(|c| c / n)
    }

    /// Half-angle of the cone around the view axis that holds the viewport.
    fn half_angle(&self) -> f64 {
        let (w, h) = (self.viewport.0.max(1) as f64, self.viewport.1.max(1) as f64);
        let tan_v = (self.fov_deg.to_radians() / 2.0).tan();
        (tan_v * (w * w + h * h).sqrt() / h).atan()
    }

    /// Distance from the eye to a sphere (0 inside it) and whether the
    /// sphere can be seen (it meets the view cone).
    pub fn sees(&self, center: [f32; 3], radius: f32) -> (f64, bool) {
        let v = [0, 1, 2].map(|k| center[k] as f64 - self.eye[k]);
        let d = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let r = radius as f64;
        if d <= r {
            return (0.0, true);
        }
        let a = self.axis();
        let cos = (v[0] * a[0] + v[1] * a[1] + v[2] * a[2]) / d;
        let angle = cos.clamp(-1.0, 1.0).acos();
        (d - r, angle <= self.half_angle() + (r / d).asin())
    }

    /// Whether a split (or a page: its largest distance and sphere) is wanted.
    pub fn wants(&self, split_distance: f32, center: [f32; 3], radius: f32) -> bool {
        let (d, visible) = self.sees(center, radius);
        visible && split_distance as f64 >= d
    }
}

/// What a refinement asks of a file: whether a split (or a page, by its
/// largest split distance and bounding sphere) is wanted.
pub trait View {
    fn wants(&self, split_distance: f32, center: [f32; 3], radius: f32) -> bool;
    /// How urgently a wanted page is needed (larger first): by default its
    /// largest split distance over the distance to its sphere — how many
    /// times closer the viewer is than the page's coarsest wanted step.
    fn importance(&self, split_distance: f32, center: [f32; 3], radius: f32) -> f64;
}

impl View for Camera {
    fn wants(&self, split_distance: f32, center: [f32; 3], radius: f32) -> bool {
        Camera::wants(self, split_distance, center, radius)
    }
    fn importance(&self, split_distance: f32, center: [f32; 3], radius: f32) -> f64 {
        split_distance as f64 / self.sees(center, radius).0.max(1e-12)
    }
}

/// A viewer at this distance (object units) from every part of the object,
/// nothing culled: every split whose distance is at least it — the level
/// `jnd extract --distance` writes.
#[derive(Debug, Clone, Copy)]
pub struct UniformDistance(pub f64);

impl View for UniformDistance {
    fn wants(&self, split_distance: f32, _center: [f32; 3], _radius: f32) -> bool {
        split_distance as f64 >= self.0
    }
    fn importance(&self, split_distance: f32, _center: [f32; 3], _radius: f32) -> f64 {
        split_distance as f64 / self.0.max(1e-12)
    }
}
