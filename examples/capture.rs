//! Simulates the capture of every group of the paper rig and prints the kinematic errors.
//!
//! `cargo run --release --example capture`
fn main() {
    let p = dockcal::io::Problem::load(std::path::Path::new("problems/paper-rig.toml"))
        .expect("problem file");
    let t0 = std::time::Instant::now();
    let r = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).expect("capture");
    for g in &r {
        println!(
            "psi {:5.1} theta {:5.1}: dpsi {:+.5} dtheta {:+.5} dphi {:+.6} deg, rest at {:?} s, complete {}, {} steps, {} events",
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees(),
            g.error[0].to_degrees(),
            g.error[1].to_degrees(),
            g.error[2].to_degrees(),
            g.rest_time,
            g.diagnostics.complete(),
            g.stats.accepted,
            g.stats.events
        );
    }
    println!("{} groups in {:.3} s", r.len(), t0.elapsed().as_secs_f64());
}
