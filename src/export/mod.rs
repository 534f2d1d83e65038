//! The headless labelling run (`kpa --export`) and its label writers, one file per format.

pub mod bop;
pub mod checks;
pub mod coco;
pub mod error;
pub mod format;
pub mod frame;
pub mod frames_jsonl;
pub mod hdf5;
pub mod hourglass;
pub mod layout;
pub mod progress;
pub mod run;
pub mod shape_models;
pub mod split;
pub mod staging;
pub mod streamed;
pub mod summary;
pub mod writer;
pub mod yolo;
