//! The `loopcal` command's library: the commands' work (`commands`), batches of setups, the
//! HTML report and its plots, progress display, planning, the studies, the benchmarks. The
//! binary (`main.rs`) parses the command line and prints; the Python package calls
//! [`commands`].

pub mod batch;
pub mod bench;
pub mod bench_planar;
pub mod commands;
pub mod compensate;
pub mod convert;
pub mod display;
pub mod methods;
pub mod montecarlo;
pub mod pattern;
pub mod plan;
pub mod plots;
pub mod progress;
pub mod report;
pub mod report_priors;
pub mod report_selection;
pub mod study;
