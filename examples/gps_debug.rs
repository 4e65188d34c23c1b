use odocal::gps_study::{outdoor_spec, run, Cell};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let s0: u64 = a[1].parse().unwrap();
    let s1: u64 = a[2].parse().unwrap();
    for seed in s0..=s1 {
        let w: f64 = a.get(3).map_or(0.7, |x| x.parse().unwrap());
        let m: f64 = a.get(4).map_or(0.7, |x| x.parse().unwrap());
        let mut spec = outdoor_spec(
            seed,
            1500.0,
            &Cell {
                white_sd_m: w,
                markov_sd_m: m,
                ..Cell::default()
            },
        );
        if a.get(5).is_some() {
            spec.noise = odocal::model::execute::NoiseConstants::ZERO;
            if let Some(g) = &mut spec.gyro {
                g.noise_density = a[5].parse().unwrap();
            }
        }
        let (c, _) = run(&spec);
        let Some(sc) = c.gps_scale.as_ref() else {
            println!(
                "{seed}: none {:?}",
                c.warnings
                    .iter()
                    .map(|w| w.code.as_str())
                    .collect::<Vec<_>>()
            );
            continue;
        };
        let g = sc.gps.as_ref().unwrap();
        println!("{seed}: knot {:.0} {:.5} [{:.5},{:.5}] travel {:.0} drift {:.2e} noise {:?} rms {:.2} b196 {:.3} rej {}", g.heading_knot_s, sc.e_s, sc.e_s_ci95[0], sc.e_s_ci95[1], g.travel_m, g.heading_drift_radps, g.noise, g.residual_rms_m, g.beyond_1_96, g.rejected_outliers);
    }
}
