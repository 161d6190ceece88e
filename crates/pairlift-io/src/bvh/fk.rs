//! Forward kinematics of a BVH take (SPEC 9).

use super::*;

impl Bvh {
    /// World transform of each joint at frame `frame` (SPEC 9): parent × translate(OFFSET +
    /// position channels) × R, with R the rotation channels multiplied in the order listed.
    ///
    /// # Panics
    /// If `frame >= self.frame_count()`.
    pub fn world_transforms(&self, frame: usize) -> Vec<DAffine3> {
        let Some(row) = self.frame(frame) else {
            panic!(
                "frame {frame} out of range: the take has {} frames",
                self.frame_count()
            );
        };
        let mut out: Vec<DAffine3> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            let mut t = j.offset;
            let mut r = DMat3::IDENTITY;
            for (ch, v) in j.channels.iter().zip(&row[j.first_channel..]) {
                match ch {
                    Channel::Xposition => t.x += v,
                    Channel::Yposition => t.y += v,
                    Channel::Zposition => t.z += v,
                    Channel::Xrotation => r *= DMat3::from_rotation_x(v.to_radians()),
                    Channel::Yrotation => r *= DMat3::from_rotation_y(v.to_radians()),
                    Channel::Zrotation => r *= DMat3::from_rotation_z(v.to_radians()),
                }
            }
            let local = DAffine3::from_mat3_translation(r, t);
            // Parents precede children, so `out[p]` exists.
            let world = match j.parent {
                Some(p) => out[p] * local,
                None => local,
            };
            out.push(world);
        }
        out
    }

    /// World position of each joint's origin at frame `frame`, file units.
    ///
    /// # Panics
    /// If `frame >= self.frame_count()`.
    pub fn world_positions(&self, frame: usize) -> Vec<DVec3> {
        self.world_transforms(frame)
            .into_iter()
            .map(|t| t.translation)
            .collect()
    }
}
