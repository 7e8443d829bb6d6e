//! The camera and what it wants: a split is wanted when the viewer is
//! closer than its split distance (DESIGN §5: closer than that its step
//! subtends more than a just-noticeable angle), its region can be in the
//! view cone, and it does not face away (Hoppe 1997 §4: every normal of its
//! cone points away from every point of its sphere as seen from the eye;
//! the file's cones say "any direction" for open surfaces). Units: object
//! units, radians inside, degrees for the field of view.

use jnd_storage::jpm::{NormalCone, PageEntry, Split};

/// What a view is asked about: a split's region, or a page's (its largest
/// split distance, and a sphere and cone holding its splits').
#[derive(Debug, Clone, Copy)]
pub struct Region {
    pub split_distance: f32,
    pub center: [f32; 3],
    pub radius: f32,
    pub normals: NormalCone,
}

impl Region {
    pub fn of_split(s: &Split) -> Region {
        Region { split_distance: s.split_distance, center: s.vertex_at, radius: s.radius, normals: s.normals }
    }
    pub fn of_page(e: &PageEntry) -> Region {
        Region { split_distance: e.max_split_distance, center: e.center, radius: e.radius, normals: e.normals }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub eye: [f64; 3],
    pub target: [f64; 3],
    /// Full vertical field of view, degrees.
    pub fov_deg: f64,
    /// Viewport in pixels (the cone covers the wider side).
    pub viewport: (u32, u32),
    /// Leave out regions that face away. Right for an eye outside the
    /// surfaces (inside a closed one every visible face is a back face);
    /// `jnd view` turns it off when the eye is inside the file's bounding box.
    pub cull_back_faces: bool,
}

impl Camera {
    /// A camera that culls back faces.
    pub fn new(eye: [f64; 3], target: [f64; 3], fov_deg: f64, viewport: (u32, u32)) -> Camera {
        Camera { eye, target, fov_deg, viewport, cull_back_faces: true }
    }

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

    /// Whether every triangle the region holds faces away from the eye:
    /// with θ the angle between the cone's axis and the direction to the
    /// sphere's centre, β the sphere's angular radius and α the cone's
    /// half-angle, θ + α + β < 90° means every view ray into the sphere
    /// makes less than 90° with every normal in the cone.
    pub fn faces_away(&self, r: &Region) -> bool {
        let alpha = r.normals.half_angle as f64;
        if !self.cull_back_faces || r.normals.is_all() || alpha >= std::f64::consts::FRAC_PI_2 {
            return false;
        }
        let v = [0, 1, 2].map(|k| r.center[k] as f64 - self.eye[k]);
        let d = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if d <= r.radius as f64 {
            return false;
        }
        let a = r.normals.axis.map(|c| c as f64);
        let theta = ((v[0] * a[0] + v[1] * a[1] + v[2] * a[2]) / d).clamp(-1.0, 1.0).acos();
        let beta = (r.radius as f64 / d).asin();
        theta + alpha + beta < std::f64::consts::FRAC_PI_2
    }

    /// Whether a split (or a page) is wanted: near enough, in the view
    /// cone, not facing away.
    pub fn wants(&self, r: &Region) -> bool {
        let (d, visible) = self.sees(r.center, r.radius);
        visible && r.split_distance as f64 >= d && !self.faces_away(r)
    }
}

/// What a refinement asks of a file: whether a split (or a page) is wanted.
pub trait View {
    fn wants(&self, region: &Region) -> bool;
    /// How urgently a wanted page is needed (larger first): by default its
    /// largest split distance over the distance to its sphere — how many
    /// times closer the viewer is than the page's coarsest wanted step.
    fn importance(&self, region: &Region) -> f64;
}

impl View for Camera {
    fn wants(&self, region: &Region) -> bool {
        Camera::wants(self, region)
    }
    fn importance(&self, r: &Region) -> f64 {
        r.split_distance as f64 / self.sees(r.center, r.radius).0.max(1e-12)
    }
}

/// A viewer at this distance (object units) from every part of the object,
/// nothing culled: every split whose distance is at least it — the level
/// `jnd extract --distance` writes.
#[derive(Debug, Clone, Copy)]
pub struct UniformDistance(pub f64);

impl View for UniformDistance {
    fn wants(&self, r: &Region) -> bool {
        r.split_distance as f64 >= self.0
    }
    fn importance(&self, r: &Region) -> f64 {
        r.split_distance as f64 / self.0.max(1e-12)
    }
}
