//! Pooling layers over [B, C, H, W]; they own nothing.

use crate::module::{Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Pool2d, Result};

pub struct MaxPool2d(pub Pool2d);
pub struct AvgPool2d(pub Pool2d);
/// [B, C, H, W] -> [B, C].
pub struct GlobalAvgPool2d;

impl MaxPool2d {
    pub fn new(k: usize, stride: usize, padding: usize) -> Self {
        MaxPool2d(Pool2d::new(k, stride, padding))
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.max_pool2d(&self.0)
    }
}

impl AvgPool2d {
    pub fn new(k: usize, stride: usize, padding: usize) -> Self {
        AvgPool2d(Pool2d::new(k, stride, padding))
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.avg_pool2d(&self.0)
    }
}

impl GlobalAvgPool2d {
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.global_avg_pool2d()
    }
}

impl Module for MaxPool2d {
    fn visit(&self, _: &mut Visitor<'_>) {}
}
impl Module for AvgPool2d {
    fn visit(&self, _: &mut Visitor<'_>) {}
}
impl Module for GlobalAvgPool2d {
    fn visit(&self, _: &mut Visitor<'_>) {}
}
