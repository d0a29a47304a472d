//! Adam over the 7 layout parameters.

use super::config::AdamConfig;
use super::loss::{ParamGrad, Params};
use glam::Vec3;

/// Adam state for the 7 parameters.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Adam {
    pub(super) m: [f32; 7],
    pub(super) v: [f32; 7],
    pub(super) t: i32,
}

impl Adam {
    pub(super) fn step(&mut self, params: &mut Params, grad: &ParamGrad, cfg: &AdamConfig) {
        self.t += 1;
        let g = [
            grad.translation.x,
            grad.translation.y,
            grad.translation.z,
            grad.rotation_increment.x,
            grad.rotation_increment.y,
            grad.rotation_increment.z,
            grad.rho,
        ];
        let lr = [
            cfg.lr_translation,
            cfg.lr_translation,
            cfg.lr_translation,
            cfg.lr_rotation,
            cfg.lr_rotation,
            cfg.lr_rotation,
            cfg.lr_scale,
        ];
        let bc1 = 1.0 - cfg.beta1.powi(self.t);
        let bc2 = 1.0 - cfg.beta2.powi(self.t);
        let mut delta = [0.0f32; 7];
        for k in 0..7 {
            let gk = if g[k].is_finite() { g[k] } else { 0.0 };
            self.m[k] = cfg.beta1 * self.m[k] + (1.0 - cfg.beta1) * gk;
            self.v[k] = cfg.beta2 * self.v[k] + (1.0 - cfg.beta2) * gk * gk;
            let m_hat = self.m[k] / bc1;
            let v_hat = self.v[k] / bc2;
            delta[k] = lr[k] * m_hat / (v_hat.sqrt() + cfg.eps);
        }
        params.translation -= Vec3::new(delta[0], delta[1], delta[2]);
        params.rotation_increment -= Vec3::new(delta[3], delta[4], delta[5]);
        params.rho -= delta[6];
    }
}
