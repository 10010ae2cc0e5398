//! dockcal's integration tests: one test crate, so that a change relinks one binary.
//!
//! One module per capability; the `cli_*` modules run the real binary on files in
//! `data/` and `tests/data/`. Run one capability with a filter on the module path,
//! e.g. `cargo test --release --test it -- plan::` (the tests of one crate run in
//! threads of one process: a test must not set environment variables or change the
//! current folder).

mod common;

mod calibrate_engine;
mod calibrate_fit;
mod calibrate_honesty;
mod calibrate_robust;
mod certificate;
mod chain;
mod cli_calibrate;
mod cli_compensate;
mod cli_conventions;
mod cli_dynamics;
mod cli_errors;
mod cli_outputs;
mod cli_plan;
mod cli_report;
mod cli_residuals;
mod cli_run;
mod cli_simulate;
mod cli_terms;
mod cli_validation;
mod closed_loop;
mod compensate;
mod compensate_3d;
mod compensate_coverage;
mod compensate_margin;
mod compensate_optimal;
mod compensate_phi;
mod compensate_terms;
mod dynamics;
mod large_logs;
mod layers;
mod model_reference;
mod pinned_fits;
mod plan;
mod readers;
mod record;
mod record_pg;
mod report_figures;
mod residual_stream;
mod table_crate;
mod terms;
mod tpoint;
