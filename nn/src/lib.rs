//! Neural-network layers, optimisers and checkpoints on the autograd engine.
//!
//! - [`module`]: the `Module` trait (one `visit` per layer), named parameters, buffers,
//!   train/eval, freezing, counting, `load_state_dict`; [`Init`] (dtype + seeded RNG).
//! - Layers, one file each: [`linear`], [`embedding`], [`layer_norm`], [`dropout`],
//!   [`activation`], [`mlp`], [`attention`], [`transformer`], [`conv`], [`batch_norm`],
//!   [`pool`], [`resnet`], [`vit`]; PyTorch initialisation in [`init`].
//! - [`optim`]: AdamW, SGD, gradient clipping, LR schedules.
//! - [`checkpoint`] over [`safetensors`] (hand-written reader/writer, [`json`]).
//! - [`gradcheck`]: finite-difference checks of a whole module's parameters.
//!
//! Shape letters: B batch, T tokens, D width, h heads, C channels, H, W image size.

pub mod activation;
pub mod attention;
pub mod batch_norm;
pub mod checkpoint;
pub mod conv;
pub mod dropout;
pub mod embedding;
pub mod gradcheck;
pub mod init;
pub mod json;
pub mod layer_norm;
pub mod linear;
pub mod mlp;
pub mod module;
pub mod optim;
pub mod pool;
pub mod resnet;
pub mod safetensors;
pub mod transformer;
pub mod vit;

pub use activation::Activation;
pub use attention::{masked_softmax, MultiHeadAttention};
pub use batch_norm::BatchNorm2d;
pub use checkpoint::{save_checkpoint, Checkpoint, SaveOptions, StateDict};
pub use conv::Conv2d;
pub use dropout::Dropout;
pub use embedding::{Embedding, Parameter};
pub use layer_norm::LayerNorm;
pub use linear::Linear;
pub use mlp::Mlp;
pub use module::{Entry, Init, LoadOptions, LoadReport, Mode, Module, ModuleExt, Visitor};
pub use optim::{clip_grad_norm, AdamW, AdamWConfig, LrSchedule, Optimizer, Sgd, SgdConfig};
pub use pool::{AvgPool2d, GlobalAvgPool2d, MaxPool2d};
pub use resnet::{BasicBlock, ResNet, ResNetConfig};
pub use transformer::{BlockConfig, TransformerBlock};
pub use vit::{Vit, VitConfig};
