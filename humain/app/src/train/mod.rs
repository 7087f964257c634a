//! Training: augmentation, frozen caches, the shared loop, the teacher's task, the
//! student's distillation task, the navigation baselines' task and the human forecaster's.

pub mod augment;
pub mod baseline;
pub mod cache;
pub mod distill;
pub mod fit;
pub mod hst;
pub mod teacher;
