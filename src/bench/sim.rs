//! `nighthawk bench sim`: the simulator's render speed.

use anyhow::Result;

use super::process_cpu_s;

pub fn bench_sim(frames: u64) -> Result<()> {
    use nighthawk_sim::bench::render_speed;
    println!("simulator render speed, 640x480 Mono8, walking at 0.4 m/s, 15 ms exposure, LED at 50 %, {frames} frames per row");
    println!(
        "(walking: rays cast for every sub-frame pose; sliding: the camera only moves along the axis, its rays \
         cast once, as before the gait existed. Cameras and kernels alternate in rounds; CPU ms/frame counts \
         only this process: it is what frames/s would be on an idle machine)"
    );
    let rows = render_speed(frames, &process_cpu_s)?;
    println!(
        "| {:<8} | {:<7} | {:<4} | {:>7} | {:>6} | {:>15} | {:>13} | {:>12} | {:>13} | {:>15} |",
        "camera",
        "place",
        "blur",
        "threads",
        "kernel",
        "frames/s (wall)",
        "wall ms/frame",
        "CPU ms/frame",
        "CPU vs scalar",
        "CPU vs sliding"
    );
    println!(
        "|{:-<10}|{:-<9}|{:-<6}|{:-<9}|{:-<8}|{:-<17}|{:-<15}|{:-<14}|{:-<15}|{:-<17}|",
        "", "", "", "", "", "", "", "", "", ""
    );
    let cpu_of = |camera: &str, row: &nighthawk_sim::bench::RenderSpeed, kernel| {
        rows.iter()
            .find(|other| {
                other.camera == camera
                    && other.place == row.place
                    && other.blur_samples == row.blur_samples
                    && other.threads == row.threads
                    && other.kernel == kernel
            })
            .map_or(f64::NAN, |other| other.cpu_ms_per_frame)
    };
    for row in &rows {
        println!(
            "| {:<8} | {:<7} | {:<4} | {:>7} | {:>6} | {:>15.0} | {:>13.2} | {:>12.2} | {:>12.2}x | {:>14.2}x |",
            row.camera,
            row.place,
            row.blur_samples,
            row.threads,
            format!("{:?}", row.kernel).to_lowercase(),
            row.frames_per_s,
            row.wall_ms_per_frame,
            row.cpu_ms_per_frame,
            cpu_of(row.camera, row, nighthawk_sim::Kernel::Scalar) / row.cpu_ms_per_frame,
            cpu_of("sliding", row, row.kernel) / row.cpu_ms_per_frame,
        );
    }
    Ok(())
}
