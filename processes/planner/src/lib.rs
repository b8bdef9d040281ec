//! The tidyarm planner: object modelling and grasp planning from wrist-camera frames
//! (`vision`, `grasp`), placement on the tray (`place`) and the `planner/grasp` server (`serve`).
//! The evaluation against the simulator's judge and the grasp benchmark are simulator tools:
//! `tidyarm-sim eval-grasp` and `tidyarm-sim bench-grasp` (crate `tidyarm-harness`).

pub mod grasp;
pub mod place;
pub mod serve;
pub mod vision;
