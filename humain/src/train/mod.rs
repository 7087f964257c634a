//! Training: batches to tensors, frozen caches, the shared loop, the teacher's task and the
//! student's distillation task.

pub mod augment;
pub mod batch;
pub mod cache;
pub mod distill;
pub mod fit;
pub mod teacher;
