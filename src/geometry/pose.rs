//! Object poses: rotation, translation and size, `camera_from_object`.

use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The pose and size of an object in the camera frame.
///
/// `p_camera = rotation · (size_m · p_object) + translation_m`, where `p_object` is in the NOCS
/// canonical frame (box centred, y up, box diagonal 1) and `size_m` is the box diagonal in metres.
///
/// In JSON it reads `{"rotation_wxyz": [w, x, y, z], "translation_m": [x, y, z], "size_m": s}`;
/// reading refuses what no pose is ([`POSE_LIMITS`]): a quaternion that is not unit, a
/// translation or size that is not finite, a size that is not positive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PoseJson", into = "PoseJson")]
pub struct ObjectPose {
    pub rotation: UnitQuaternion<f32>,
    pub translation_m: Vector3<f32>,
    pub size_m: f32,
}

/// The documented JSON shape of a pose (quaternion in `w, x, y, z` order).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseJson {
    rotation_wxyz: [f32; 4],
    translation_m: [f32; 3],
    size_m: f32,
}

/// What a pose read from a file must satisfy: `|‖q‖ − 1| ≤ 1e-3` (written quaternions are unit
/// to float precision; a zero or garbage one is not a rotation), `|t|` finite and at most
/// 1000 m in each axis, `0 < size ≤ 1000` m.
pub const POSE_LIMITS: &str = "unit quaternion (within 1e-3), finite translation within 1000 m, \
                               size in (0, 1000] m";

impl TryFrom<PoseJson> for ObjectPose {
    type Error = String;

    fn try_from(j: PoseJson) -> Result<Self, String> {
        let [w, x, y, z] = j.rotation_wxyz;
        let norm = (w * w + x * x + y * y + z * z).sqrt();
        // NaN fails the test too.
        let unit = (norm - 1.0).abs() <= 1e-3;
        if !unit {
            return Err(format!(
                "rotation_wxyz {:?} is not a unit quaternion (norm {norm}); a pose needs a {POSE_LIMITS}",
                j.rotation_wxyz
            ));
        }
        if !j.translation_m.iter().all(|t| t.abs() <= 1000.0) {
            return Err(format!(
                "translation_m {:?} is not a place; a pose needs a {POSE_LIMITS}",
                j.translation_m
            ));
        }
        if !(j.size_m > 0.0 && j.size_m <= 1000.0) {
            return Err(format!(
                "size_m {} is not a size; a pose needs a {POSE_LIMITS}",
                j.size_m
            ));
        }
        Ok(ObjectPose {
            rotation: UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z)),
            translation_m: Vector3::from(j.translation_m),
            size_m: j.size_m,
        })
    }
}

impl From<ObjectPose> for PoseJson {
    fn from(p: ObjectPose) -> Self {
        let q = p.rotation.quaternion();
        PoseJson {
            rotation_wxyz: [q.w, q.i, q.j, q.k],
            translation_m: p.translation_m.into(),
            size_m: p.size_m,
        }
    }
}

impl ObjectPose {
    /// A pose from its parts.
    pub fn new(rotation: UnitQuaternion<f32>, translation_m: Vector3<f32>, size_m: f32) -> Self {
        ObjectPose {
            rotation,
            translation_m,
            size_m,
        }
    }

    /// The identity rotation at `translation_m`, with size 1 (for scene geometry in metres).
    pub fn at(translation_m: Vector3<f32>) -> Self {
        ObjectPose::new(UnitQuaternion::identity(), translation_m, 1.0)
    }

    /// Map a canonical-frame point into the camera frame.
    pub fn transform_point(&self, p_object: &Point3<f32>) -> Point3<f32> {
        Point3::from(self.rotation * (p_object.coords * self.size_m) + self.translation_m)
    }

    /// Map a camera-frame point into the canonical frame.
    pub fn inverse_transform_point(&self, p_camera: &Point3<f32>) -> Point3<f32> {
        Point3::from(self.rotation.inverse() * (p_camera.coords - self.translation_m) / self.size_m)
    }

    /// The rotation as a matrix.
    pub fn rotation_matrix(&self) -> Rotation3<f32> {
        self.rotation.to_rotation_matrix()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_that_is_no_pose_is_refused_when_read() {
        let read = |q: &str, t: &str, s: &str| {
            let text = format!(r#"{{"rotation_wxyz": {q}, "translation_m": {t}, "size_m": {s}}}"#);
            serde_json::from_str::<ObjectPose>(&text).map_err(|e| e.to_string())
        };
        assert!(read("[1, 0, 0, 0]", "[0.1, 0, 0.8]", "0.2").is_ok());
        for (q, t, s, needle) in [
            ("[0, 0, 0, 0]", "[0, 0, 1]", "0.2", "not a unit quaternion"),
            ("[2, 0, 0, 0]", "[0, 0, 1]", "0.2", "not a unit quaternion"),
            ("[1, 0, 0, 0]", "[0, 0, 1e30]", "0.2", "not a place"),
            ("[1, 0, 0, 0]", "[0, 0, 1]", "-0.2", "not a size"),
            ("[1, 0, 0, 0]", "[0, 0, 1]", "0", "not a size"),
        ] {
            let err = read(q, t, s).unwrap_err();
            assert!(err.contains(needle), "{q} {t} {s}: {err}");
        }
    }

    #[test]
    fn transform_and_inverse_round_trip() {
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0),
            Vector3::new(0.1, -0.2, 0.9),
            0.25,
        );
        let p = Point3::new(0.3, -0.2, 0.1);
        let q = pose.inverse_transform_point(&pose.transform_point(&p));
        assert!((p - q).norm() < 1e-5);
    }

    #[test]
    fn json_uses_wxyz_order() {
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
            Vector3::new(0.1, 0.2, 0.3),
            0.5,
        );
        let text = serde_json::to_string(&pose).unwrap();
        assert!(text.contains("rotation_wxyz"), "{text}");
        let w = (0.5f32).cos();
        assert!(
            text.starts_with(&format!("{{\"rotation_wxyz\":[{w}")),
            "{text}"
        );
        let back: ObjectPose = serde_json::from_str(&text).unwrap();
        assert!((back.rotation.angle_to(&pose.rotation)) < 1e-6);
    }
}
