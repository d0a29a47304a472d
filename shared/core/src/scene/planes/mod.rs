//! Background planes (paper Sec. 3.2): from the background point cloud (camera frame, metres),
//! estimate normals, partition the points by normal direction, fit each region's planes by
//! RANSAC and then by the constrained least squares of Eq. 4 (`min sum (n.b + d)^2`, `|n| = 1`:
//! the eigenvector of the smallest eigenvalue of the inliers' covariance), denoise the inliers
//! by projecting them onto their plane, mesh every plane as a textured planar polygon, label it
//! floor / table / wall / ceiling from its normal relative to gravity, and calibrate the
//! background's scale against the foreground.
//!
//! Meshing is a documented simplification instead of the paper's plane-guided Poisson
//! reconstruction: the inliers are projected into 2D plane coordinates, rasterised into an
//! occupancy grid (closed by one cell to bridge sampling gaps) and every occupied cell becomes
//! two triangles (or, with [`PlaneOutline::ConvexHull`], the convex hull is fan-triangulated).
//! UVs are the vertices projected into the input camera (`u / width`, `v / height`), so the
//! object-free photo is the texture of every plane.
//!
//! Conventions: a plane is `n . p + d = 0` with `|n| = 1`, oriented towards the camera (the
//! camera centre, the origin, is on the positive side, so `d > 0` is the camera's distance).
//!
//! Files: `fit.rs` fitting and meshing, `scale.rs` the scale calibration, `placement.rs` the
//! planes' layout; this file re-exports their public items.

mod fit;
mod placement;
mod scale;

pub use fit::{
    convex_hull, estimate_normals, fit_background_planes, BackgroundPlane, BackgroundResult, PlaneFitConfig,
    PlaneLabel, PlaneOutline, PlanesError,
};
pub use placement::{
    apply_plane_placement, background_layout_config, place_background_planes, plane_placement_problem, PlanePlacement,
    PlanePlacementProblem,
};
pub use scale::{apply_background_scale, calibrate_background_scale, ContactObservation, ScaleCalibration};
