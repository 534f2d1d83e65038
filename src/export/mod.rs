//! The headless labelling run (`kpa --export`) and its label writers, one file per format.

pub mod coco;
pub mod hdf5;
pub mod layout;
pub mod progress;
pub mod run;
pub mod staging;
pub mod streamed;
pub mod writers;
