//! The paper's experiments (`humain paper`): what is trained in each world and seed
//! (`runs`), at which sizes (`scale`), how the seeds are summarised (`seeds`), and the
//! tables (`tables`) and qualitative figure (`figure`) made of them. `cli/paper.rs` drives
//! them.

pub mod figure;
pub mod runs;
pub mod scale;
pub mod seeds;
pub mod tables;
