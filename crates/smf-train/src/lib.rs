//! smf-train: supervised pre-training and dual-branch self-supervised fine-tuning (paper §3.5,
//! §4.1), with a checkpointable AdamW, step schedules, atomic checkpoints and exact resume,
//! JSONL metrics, PNG curves and periodic evaluation.

pub mod cadence;
pub mod checkpoint;
pub mod config;
pub mod config_changes;
pub mod config_file;
pub mod eval;
pub mod log;
pub mod network;
pub mod optim;
pub mod plot;
pub mod run_lock;
pub mod schedule;
pub mod self_training;
pub mod steps;
pub mod trainer;
pub mod viz;

pub use config::{EvalConfig, StageConfig, TrainConfig};
pub use optim::{AdamW, AdamWConfig, Group};
pub use schedule::ScheduleConfig;
pub use trainer::{RunOptions, Stage, StageReport, Trainer};
