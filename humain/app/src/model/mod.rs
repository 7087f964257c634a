//! The paper's models: configuration, the frozen backbone, the body-part-aware human
//! encoder, the Oracle Teacher and the Sensorimotor Student, and their losses.

pub mod backbone;
pub mod baselines;
pub mod batch;
pub mod bundle;
pub mod config;
pub mod hst;
pub mod human_encoder;
pub mod loss;
pub mod student;
pub mod teacher;

pub use config::{ModelConfig, Variant};
pub use student::{Student, StudentOutput};
pub use teacher::{Teacher, TeacherInput, TeacherOutput};

#[cfg(test)]
mod tests;
