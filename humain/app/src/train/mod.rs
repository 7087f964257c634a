//! Training: augmentation, frozen caches, the shared loop, the teacher's task and the
//! student's distillation task.

pub mod augment;
pub mod cache;
pub mod distill;
pub mod fit;
pub mod teacher;
