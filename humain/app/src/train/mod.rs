//! Training: augmentation, frozen caches, the shared loop, the teacher's task, the
//! student's distillation task and the navigation baselines' task.

pub mod augment;
pub mod baseline;
pub mod cache;
pub mod distill;
pub mod fit;
pub mod teacher;
