//! Scene editing without a GPU or a DOM: the edits a user makes in the viewer (move, rotate,
//! scale, delete), their undo/redo history, the gizmo math that turns a mouse drag into a pose
//! change, and ray picking against asset meshes.
//!
//! Frames: poses are the scene's `camera_from_object` (OpenCV camera frame, metres). The viewer
//! draws in the glTF frame (`world = gltf_from_opencv * camera`, a 180 degree turn about x);
//! [`world_from_object`] and [`camera_axis_from_world`] convert between the two.

use glam::{Mat4, Quat, Vec2, Vec3};

use crate::geom::camera::gltf_from_opencv_matrix;
use crate::geom::mesh::Mesh;
use crate::geom::pose::Similarity;
use crate::scene::{Asset, Scene};

/// Radians of rotation per pixel of drag in rotate mode.
pub const ROTATE_RAD_PER_PX: f32 = 0.01;
/// Scale drag: the scale is multiplied by `exp(px * SCALE_LOG_PER_PX)`.
pub const SCALE_LOG_PER_PX: f32 = 0.005;
/// Smallest scale an edit may set (keeps poses invertible).
pub const MIN_SCALE: f32 = 1e-4;

/// Errors of scene edits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    #[error("no asset with id {0:?}")]
    UnknownAsset(String),
    #[error("asset index {index} is beyond the {count} assets")]
    BadIndex { index: usize, count: usize },
    #[error("nothing to {0}")]
    EmptyHistory(&'static str),
}

/// One reversible change of a scene.
#[derive(Debug, Clone, PartialEq)]
pub enum Edit {
    /// The pose of asset `id` went from `before` to `after`.
    SetPose { id: String, before: Similarity, after: Similarity },
    /// `asset` was removed from position `index`.
    Delete { index: usize, asset: Box<Asset> },
}

fn index_of(scene: &Scene, id: &str) -> Result<usize, EditError> {
    scene.assets.iter().position(|a| a.id == id).ok_or_else(|| EditError::UnknownAsset(id.to_owned()))
}

impl Edit {
    /// Applies the edit to `scene`.
    ///
    /// # Errors
    /// [`EditError::UnknownAsset`] / [`EditError::BadIndex`] when the scene does not hold the
    /// asset the edit refers to (the scene is left unchanged).
    pub fn apply(&self, scene: &mut Scene) -> Result<(), EditError> {
        match self {
            Self::SetPose { id, after, .. } => {
                let i = index_of(scene, id)?;
                scene.assets[i].camera_from_object = *after;
            }
            Self::Delete { index, asset } => {
                let i = index_of(scene, &asset.id)?;
                if i != *index {
                    return Err(EditError::BadIndex { index: *index, count: scene.assets.len() });
                }
                scene.assets.remove(i);
            }
        }
        Ok(())
    }

    /// Undoes the edit on `scene` (which must be in the state right after [`Edit::apply`]).
    ///
    /// # Errors
    /// As [`Edit::apply`].
    pub fn revert(&self, scene: &mut Scene) -> Result<(), EditError> {
        match self {
            Self::SetPose { id, before, .. } => {
                let i = index_of(scene, id)?;
                scene.assets[i].camera_from_object = *before;
            }
            Self::Delete { index, asset } => {
                if *index > scene.assets.len() {
                    return Err(EditError::BadIndex { index: *index, count: scene.assets.len() });
                }
                scene.assets.insert(*index, (**asset).clone());
            }
        }
        Ok(())
    }
}

/// The scene plus its undo/redo history.
#[derive(Debug, Clone, Default)]
pub struct EditableScene {
    pub scene: Scene,
    undo: Vec<Edit>,
    redo: Vec<Edit>,
}

impl EditableScene {
    pub fn new(scene: Scene) -> Self {
        Self { scene, undo: Vec::new(), redo: Vec::new() }
    }

    /// Applies `edit`, records it for undo and clears the redo list.
    ///
    /// # Errors
    /// As [`Edit::apply`]; nothing is recorded then.
    pub fn apply(&mut self, edit: Edit) -> Result<(), EditError> {
        edit.apply(&mut self.scene)?;
        self.undo.push(edit);
        self.redo.clear();
        Ok(())
    }

    /// Sets asset `id`'s pose as one undoable edit (a no-op pose change is not recorded).
    ///
    /// # Errors
    /// [`EditError::UnknownAsset`].
    pub fn set_pose(&mut self, id: &str, after: Similarity) -> Result<(), EditError> {
        let before = self.scene.assets[index_of(&self.scene, id)?].camera_from_object;
        if before == after {
            return Ok(());
        }
        self.apply(Edit::SetPose { id: id.to_owned(), before, after })
    }

    /// Deletes asset `id` as one undoable edit.
    ///
    /// # Errors
    /// [`EditError::UnknownAsset`].
    pub fn delete(&mut self, id: &str) -> Result<(), EditError> {
        let index = index_of(&self.scene, id)?;
        let asset = Box::new(self.scene.assets[index].clone());
        self.apply(Edit::Delete { index, asset })
    }

    /// Undoes the last edit; returns it.
    ///
    /// # Errors
    /// [`EditError::EmptyHistory`] when there is nothing to undo.
    pub fn undo(&mut self) -> Result<&Edit, EditError> {
        let edit = self.undo.pop().ok_or(EditError::EmptyHistory("undo"))?;
        if let Err(e) = edit.revert(&mut self.scene) {
            self.undo.push(edit);
            return Err(e);
        }
        self.redo.push(edit);
        self.redo.last().ok_or(EditError::EmptyHistory("undo"))
    }

    /// Redoes the last undone edit; returns it.
    ///
    /// # Errors
    /// [`EditError::EmptyHistory`] when there is nothing to redo.
    pub fn redo(&mut self) -> Result<&Edit, EditError> {
        let edit = self.redo.pop().ok_or(EditError::EmptyHistory("redo"))?;
        if let Err(e) = edit.apply(&mut self.scene) {
            self.redo.push(edit);
            return Err(e);
        }
        self.undo.push(edit);
        self.undo.last().ok_or(EditError::EmptyHistory("redo"))
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }
}

/// What a gizmo drag changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GizmoMode {
    #[default]
    Translate,
    Rotate,
    Scale,
}

impl GizmoMode {
    pub fn name(self) -> &'static str {
        match self {
            Self::Translate => "translate",
            Self::Rotate => "rotate",
            Self::Scale => "scale",
        }
    }
}

/// The viewer's world frame (glTF: y up) from the scene's camera frame (OpenCV: y down).
pub fn world_from_camera() -> Mat4 {
    gltf_from_opencv_matrix()
}

/// The matrix the viewer draws an asset with.
pub fn world_from_object(pose: &Similarity) -> Mat4 {
    world_from_camera() * pose.to_mat4()
}

/// A world-frame direction (e.g. the gizmo's x/y/z axis) in the camera frame.
pub fn camera_axis_from_world(axis_in_world: Vec3) -> Vec3 {
    world_from_camera().inverse().transform_vector3(axis_in_world)
}

/// The pose after a gizmo drag of `amount` along/about `axis_in_camera` (unit, camera frame),
/// rotating and scaling about `pivot_in_camera` (e.g. the asset's centre):
/// translate moves by `amount` metres; rotate turns by `amount` radians; scale multiplies the
/// scale by `exp(amount)` (never below [`MIN_SCALE`]).
pub fn apply_gizmo(
    pose: &Similarity,
    mode: GizmoMode,
    axis_in_camera: Vec3,
    pivot_in_camera: Vec3,
    amount: f32,
) -> Similarity {
    let axis = axis_in_camera.normalize_or(Vec3::X);
    match mode {
        GizmoMode::Translate => Similarity { translation: pose.translation + amount * axis, ..*pose },
        GizmoMode::Rotate => {
            let q = Quat::from_axis_angle(axis, amount);
            Similarity {
                rotation: (q * pose.rotation).normalize(),
                translation: q * (pose.translation - pivot_in_camera) + pivot_in_camera,
                scale: pose.scale,
            }
        }
        GizmoMode::Scale => {
            let scale = (pose.scale * amount.exp()).max(MIN_SCALE);
            let k = scale / pose.scale;
            Similarity { translation: pivot_in_camera + k * (pose.translation - pivot_in_camera), scale, ..*pose }
        }
    }
}

/// Turns a screen drag `drag_px` (y down) into the gizmo amount for `mode`.
/// `axis_px_per_m` is the on-screen image of one metre along the axis at the pivot (pixels,
/// y down); translate projects the drag onto it, so the asset follows the cursor along the
/// axis. Rotate and scale use the horizontal drag.
pub fn drag_amount(mode: GizmoMode, axis_px_per_m: Vec2, drag_px: Vec2) -> f32 {
    match mode {
        GizmoMode::Translate => {
            let len2 = axis_px_per_m.length_squared();
            if len2 < 1e-6 {
                0.0
            } else {
                drag_px.dot(axis_px_per_m) / len2
            }
        }
        GizmoMode::Rotate => drag_px.x * ROTATE_RAD_PER_PX,
        GizmoMode::Scale => drag_px.x * SCALE_LOG_PER_PX,
    }
}

/// Axis-aligned bounds of the mesh under `world_from_object` (`None` for an empty mesh).
pub fn world_bounds(mesh: &Mesh, world_from_object: &Mat4) -> Option<(Vec3, Vec3)> {
    let mut it = mesh.positions.iter().map(|&p| world_from_object.transform_point3(p));
    let first = it.next()?;
    Some(it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
}

/// Ray / triangle intersection (Moller-Trumbore, both faces): the ray parameter `t > 0`.
pub fn ray_triangle(origin: Vec3, dir: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Option<f32> {
    let e1 = b - a;
    let e2 = c - a;
    let p = dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = dir.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(q) * inv;
    (t > 0.0).then_some(t)
}

/// The nearest hit of the ray `origin + t * dir` (world frame) among `targets`
/// (`world_from_object`, mesh): the target's index and the world-frame distance along `dir`.
pub fn pick<'a>(targets: impl IntoIterator<Item = (Mat4, &'a Mesh)>, origin: Vec3, dir: Vec3) -> Option<(usize, f32)> {
    let dir = dir.normalize_or_zero();
    if dir == Vec3::ZERO {
        return None;
    }
    let mut best: Option<(usize, f32)> = None;
    for (i, (m, mesh)) in targets.into_iter().enumerate() {
        let inv = m.inverse();
        if !inv.is_finite() {
            continue;
        }
        let o = inv.transform_point3(origin);
        let d = inv.transform_vector3(dir);
        for tri in mesh.indices.chunks_exact(3) {
            let [a, b, c] = [tri[0], tri[1], tri[2]].map(|k| mesh.positions.get(k as usize).copied());
            let (Some(a), Some(b), Some(c)) = (a, b, c) else { continue };
            if let Some(t) = ray_triangle(o, d, a, b, c) {
                // t is in units of |d|; map the hit back to world to compare distances.
                let hit_world = m.transform_point3(o + t * d);
                let dist = (hit_world - origin).dot(dir);
                if best.is_none_or(|(_, bd)| dist < bd) {
                    best = Some((i, dist));
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::mesh::PbrMaterial;
    use crate::scene::AssetKind;

    fn quad_mesh() -> Mesh {
        Mesh {
            positions: vec![
                Vec3::new(-0.5, -0.5, 0.0),
                Vec3::new(0.5, -0.5, 0.0),
                Vec3::new(0.5, 0.5, 0.0),
                Vec3::new(-0.5, 0.5, 0.0),
            ],
            normals: vec![],
            uvs: vec![],
            colors: vec![],
            indices: vec![0, 1, 2, 0, 2, 3],
            material: PbrMaterial::default(),
        }
    }

    fn asset(id: &str, t: Vec3) -> Asset {
        Asset {
            id: id.to_owned(),
            name: id.to_owned(),
            kind: AssetKind::Foreground,
            label: None,
            mesh: quad_mesh(),
            camera_from_object: Similarity::new(Quat::IDENTITY, t, 1.0),
        }
    }

    fn scene() -> Scene {
        Scene { camera: None, assets: vec![asset("a", Vec3::new(0.0, 0.0, 1.0)), asset("b", Vec3::new(1.0, 0.0, 2.0))] }
    }

    #[test]
    fn undo_redo_restores_poses_and_deletions() {
        let original = scene();
        let mut s = EditableScene::new(original.clone());
        let moved = Similarity::new(Quat::from_rotation_y(0.3), Vec3::new(0.1, 0.2, 1.5), 2.0);
        s.set_pose("a", moved).unwrap();
        s.delete("b").unwrap();
        assert_eq!(s.scene.assets.len(), 1);
        assert_eq!(s.scene.assets[0].camera_from_object, moved);
        s.undo().unwrap();
        assert_eq!(s.scene.assets.len(), 2);
        assert_eq!(s.scene.assets[1], original.assets[1]);
        s.undo().unwrap();
        assert_eq!(s.scene, original);
        assert_eq!(s.undo().unwrap_err(), EditError::EmptyHistory("undo"));
        s.redo().unwrap();
        s.redo().unwrap();
        assert_eq!(s.scene.assets.len(), 1);
        assert_eq!(s.scene.assets[0].camera_from_object, moved);
        assert!(s.redo().is_err());
        // A new edit after an undo drops the redo list.
        s.undo().unwrap();
        s.set_pose("b", Similarity::IDENTITY).unwrap();
        assert!(!s.can_redo());
    }

    #[test]
    fn edits_on_missing_assets_are_refused_without_change() {
        let mut s = EditableScene::new(scene());
        assert_eq!(s.set_pose("zz", Similarity::IDENTITY).unwrap_err(), EditError::UnknownAsset("zz".to_owned()));
        assert!(s.delete("zz").is_err());
        assert!(!s.can_undo());
        assert_eq!(s.scene, scene());
    }

    #[test]
    fn gizmo_rotate_and_scale_keep_the_pivot_fixed() {
        let pose = Similarity::new(Quat::from_rotation_z(0.4), Vec3::new(0.3, -0.2, 1.2), 1.5);
        let pivot_in_object = Vec3::new(0.1, 0.2, -0.05);
        let pivot = pose.transform_point(pivot_in_object);
        for (mode, amount) in [(GizmoMode::Rotate, 0.7), (GizmoMode::Scale, 0.3)] {
            let after = apply_gizmo(&pose, mode, Vec3::new(0.0, 1.0, 1.0), pivot, amount);
            assert!((after.transform_point(pivot_in_object) - pivot).length() < 1e-5, "{mode:?}");
        }
        let rotated = apply_gizmo(&pose, GizmoMode::Rotate, Vec3::Y, pivot, 0.7);
        let angle = (rotated.rotation * pose.rotation.conjugate()).angle_between(Quat::IDENTITY);
        assert!((angle - 0.7).abs() < 1e-4);
        let scaled = apply_gizmo(&pose, GizmoMode::Scale, Vec3::X, pivot, 0.3);
        assert!((scaled.scale - 1.5 * 0.3f32.exp()).abs() < 1e-5);
        let moved = apply_gizmo(&pose, GizmoMode::Translate, Vec3::new(0.0, 0.0, 2.0), pivot, 0.25);
        assert!((moved.translation - (pose.translation + Vec3::new(0.0, 0.0, 0.25))).length() < 1e-6);
    }

    #[test]
    fn translate_drag_follows_the_cursor_along_the_axis() {
        // One metre along the axis is 200 px right and 100 px up on screen.
        let axis_px = Vec2::new(200.0, -100.0);
        assert!((drag_amount(GizmoMode::Translate, axis_px, Vec2::new(100.0, -50.0)) - 0.5).abs() < 1e-6);
        // A drag perpendicular to the axis does not move.
        assert!(drag_amount(GizmoMode::Translate, axis_px, Vec2::new(50.0, 100.0)).abs() < 1e-6);
        // An axis seen end-on gives no motion rather than a huge jump.
        assert_eq!(drag_amount(GizmoMode::Translate, Vec2::ZERO, Vec2::new(10.0, 0.0)), 0.0);
        assert!((drag_amount(GizmoMode::Rotate, axis_px, Vec2::new(100.0, 0.0)) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn world_frame_is_gltf_and_axes_convert() {
        let pose = Similarity::new(Quat::IDENTITY, Vec3::new(0.1, 0.2, 0.7), 1.0);
        let p = world_from_object(&pose).transform_point3(Vec3::ZERO);
        assert!((p - Vec3::new(0.1, -0.2, -0.7)).length() < 1e-6);
        assert!((camera_axis_from_world(Vec3::Y) - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        assert!((camera_axis_from_world(Vec3::X) - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn pick_returns_the_nearest_hit_and_misses_outside() {
        let s = scene();
        let targets = || s.assets.iter().map(|a| (world_from_object(&a.camera_from_object), &a.mesh));
        // Looking down -z (world) from the origin: asset a is at world z -1, b at x 1, z -2.
        let hit = pick(targets(), Vec3::ZERO, Vec3::NEG_Z).unwrap();
        assert_eq!(hit.0, 0);
        assert!((hit.1 - 1.0).abs() < 1e-5);
        let hit = pick(targets(), Vec3::new(1.0, 0.1, 0.0), Vec3::NEG_Z).unwrap();
        assert_eq!(hit.0, 1);
        assert!((hit.1 - 2.0).abs() < 1e-5);
        assert!(pick(targets(), Vec3::new(0.0, 0.8, 0.0), Vec3::NEG_Z).is_none());
        // Scaled asset: distance stays in world units.
        let mut big = s.clone();
        big.assets[0].camera_from_object.scale = 4.0;
        let hit = pick(
            big.assets.iter().map(|a| (world_from_object(&a.camera_from_object), &a.mesh)),
            Vec3::new(1.5, 0.0, 0.0),
            Vec3::NEG_Z,
        )
        .unwrap();
        assert_eq!(hit.0, 0);
        assert!((hit.1 - 1.0).abs() < 1e-5);
    }

    #[test]
    fn bounds_of_a_posed_mesh() {
        let m = world_from_object(&Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 1.0), 2.0));
        let (lo, hi) = world_bounds(&quad_mesh(), &m).unwrap();
        assert!((lo - Vec3::new(-1.0, -1.0, -1.0)).length() < 1e-6 && (hi - Vec3::new(1.0, 1.0, -1.0)).length() < 1e-6);
    }
}
