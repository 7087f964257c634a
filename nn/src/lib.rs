//! Neural-network layers, optimisers and checkpoints on the autograd engine.
//!
//! - [`module`]: the `Module` trait (one `visit` per layer), named parameters, buffers,
//!   train/eval, freezing, counting, `load_state_dict`; [`Init`] (dtype + seeded RNG).
//! - Layers, one file each: [`linear`], [`embedding`], [`layer_norm`], [`dropout`],
//!   [`activation`], [`mlp`], [`attention`], [`transformer`], [`conv`], [`batch_norm`],
//!   [`pool`], [`resnet`], [`vit`]; for the navigation baselines [`group_norm`],
//!   [`squeeze_excite`], [`inverted_residual`] (MobileNetV2 / MBConv) and the
//!   [`mobile_net`] encoder built of them, [`conv1d`] (and
//!   nearest upsampling), [`timestep`] (sinusoidal embedding); PyTorch initialisation in
//!   [`init`].
//! - [`optim`]: AdamW, SGD, gradient clipping, LR schedules; [`work_scope`]: a burst of
//!   work (a training step, a planned frame) that keeps the thread pool awake.
//! - [`checkpoint`] over [`safetensors`] (tensors to and from the byte-level reader and
//!   writer of `humain-safetensors`).
//!
//! Shape letters: B batch, T tokens, D width, h heads, C channels, H, W image size.
//!
//! ```
//! use humain_autograd::Var;
//! use humain_nn::*;
//! use humain_tensor::{DType, Rng};
//!
//! // Build (f32; Init::f64 for gradient checks) and run a pre-LN block on [B, T, D].
//! let block = TransformerBlock::new(&BlockConfig::new(8, 2), &mut Init::f32(0)).unwrap();
//! let x = Var::constant(Rng::new(1).normal_tensor(&[2, 3, 8], 0.0, 1.0, DType::F32));
//! let loss = block.forward(&x, None).unwrap().square().unwrap().mean_all().unwrap();
//! assert_eq!(block.get("attn.q.weight").unwrap().shape(), [8, 8]);
//!
//! // One AdamW step on every trainable parameter.
//! let mut opt = AdamW::new(block.trainable_parameters(), AdamWConfig::default());
//! let mut grads = loss.backward().unwrap();
//! clip_grad_norm(&mut grads, &block.parameters(), 1.0).unwrap();
//! opt.step(&grads).unwrap();
//!
//! // Save model + optimiser + config atomically, then load into a fresh model.
//! let path = std::env::temp_dir().join(format!("nn-doc-{}.safetensors", std::process::id()));
//! let mut metadata = std::collections::BTreeMap::new();
//! metadata.insert("config".to_string(), "{\"dim\": 8}".to_string());
//! save_checkpoint(&path, &block, &SaveOptions { optimizer: Some(&opt), metadata, ..Default::default() }).unwrap();
//! let fresh = TransformerBlock::new(&BlockConfig::new(8, 2), &mut Init::f32(7)).unwrap();
//! let ckpt = Checkpoint::load(&path).unwrap();
//! let report = ckpt.load_into(&fresh, LoadOptions::default()).unwrap(); // strict
//! assert!(report.missing.is_empty() && report.unexpected.is_empty());
//! ckpt.restore_optimizer(&mut opt).unwrap();
//! # std::fs::remove_file(&path).unwrap();
//! ```

pub mod activation;
pub mod attention;
pub mod batch_norm;
pub mod checkpoint;
pub mod conv;
pub mod conv1d;
pub mod dropout;
pub mod embedding;
pub mod group_norm;
pub mod init;
pub mod inverted_residual;
pub mod layer_norm;
pub mod linear;
pub mod mlp;
pub mod mobile_net;
pub mod module;
pub mod optim;
pub mod pool;
pub mod resnet;
pub mod safetensors;
pub mod squeeze_excite;
pub mod timestep;
pub mod transformer;
pub mod vit;
pub mod work_scope;

pub use activation::Activation;
pub use attention::{masked_softmax, MultiHeadAttention};
pub use batch_norm::BatchNorm2d;
pub use checkpoint::{save_checkpoint, Checkpoint, CheckpointFile, SaveOptions, StateDict};
pub use conv::Conv2d;
pub use conv1d::{upsample_nearest1d, Conv1d};
pub use dropout::Dropout;
pub use embedding::{Embedding, Parameter};
pub use group_norm::GroupNorm;
pub use inverted_residual::{InvertedResidual, InvertedResidualConfig};
pub use layer_norm::LayerNorm;
pub use linear::Linear;
pub use mlp::Mlp;
pub use mobile_net::{MobileNet, MobileNetConfig};
pub use module::{Entry, Init, LoadOptions, LoadReport, Mode, Module, ModuleExt, Visitor};
pub use optim::{clip_grad_norm, AdamW, AdamWConfig, LrSchedule, Optimizer, Sgd, SgdConfig};
pub use pool::{AvgPool2d, GlobalAvgPool2d, MaxPool2d};
pub use resnet::{BasicBlock, ResNet, ResNetConfig};
pub use squeeze_excite::SqueezeExcite;
pub use timestep::sinusoidal_embedding;
pub use transformer::{BlockConfig, TransformerBlock};
pub use vit::{Vit, VitConfig};
pub use work_scope::WorkScope;
