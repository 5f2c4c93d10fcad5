//! The physical figures the simulated culvert is built from, in one place. Each has its source
//! (`docs/simulator.md` lists them all, with the params that override them); figures no public
//! source gives are params of [`super::SimConfig`], named as assumptions there.

use std::f64::consts::PI;

/// A camera sensor as its datasheet and EMVA 1288 data describe it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSpec {
    pub name: &'static str,
    pub native_width: u32,
    pub native_height: u32,
    pub pixel_um: f64,
    /// Quantum efficiency at the peak of the mono response.
    pub quantum_efficiency: f64,
    /// Temporal dark (read) noise, electrons.
    pub dark_noise_e: f64,
    /// Saturation capacity, electrons.
    pub saturation_e: f64,
    pub adc_bits: u32,
    pub gain_max_db: f64,
}

/// FLIR Blackfly S BFS-U3-16S2M, Sony IMX273 (1/2.9", global shutter): QE 63 %, 3 e⁻ dark
/// noise, 10.5 ke⁻ saturation (EMVA 1288 data: Basler's and Balluff's IMX273 measurements),
/// 12-bit ADC, gain 0–48 dB (FLIR spec pages of the Blackfly S family).
pub const BFS_U3_16S2M: SensorSpec = SensorSpec {
    name: "FLIR Blackfly S BFS-U3-16S2M (Sony IMX273)",
    native_width: 1440,
    native_height: 1080,
    pixel_um: 3.45,
    quantum_efficiency: 0.63,
    dark_noise_e: 3.0,
    saturation_e: 10_500.0,
    adc_bits: 12,
    gain_max_db: 48.0,
};

/// Photons per second per square metre in one lux of 555 nm light: 1 lx = 1/683 W/m² there,
/// and one photon carries hc/λ = 3.579e-19 J (the SI definition of the candela).
pub const PHOTONS_PER_LUX_S_M2_555NM: f64 = 1.0 / 683.0 / 3.579e-19;

/// Reflectance of a water film at normal incidence: ((n − 1)/(n + 1))² for n = 1.333.
pub fn water_f0(refractive_index: f64) -> f64 {
    ((refractive_index - 1.0) / (refractive_index + 1.0)).powi(2)
}

/// Relative darkening of concrete's diffuse albedo when soaked: Levinson & Akbari (2002) measured
/// a mean albedo of 0.59 falling by 0.23 under simulated rain.
pub const WET_DARKENING: f32 = 0.23 / 0.59;

/// The sensor as the simulator's frames see it: `width × height` pixels over the whole native
/// array, each the sum of the native pixels it covers (signal, saturation and shot noise scale
/// with their number, read noise with its square root).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ScaledSensor {
    /// Native pixels per simulated pixel.
    pub native_per_pixel: f64,
    /// Photo-electrons per second per cd/m² of scene luminance.
    pub electrons_per_nit_s: f64,
    pub full_well_e: f64,
    pub read_noise_e: f64,
    pub dark_current_e_s: f64,
    /// Electrons per 12-bit digital number at 0 dB.
    pub electrons_per_dn: f64,
    pub adc_max: u32,
}

/// What the lens and the spectrum add to the sensor (no public figure: params).
#[derive(Debug, Clone, Copy)]
pub struct LensAndLight {
    pub f_number: f64,
    pub lens_transmission: f64,
    /// Photons per lux second square metre of the light reaching the sensor.
    pub photons_per_lux_s_m2: f64,
    /// Dark current of one native pixel, electrons per second.
    pub dark_current_e_s: f64,
}

impl SensorSpec {
    pub fn scaled(&self, width: u32, height: u32, lens: &LensAndLight) -> ScaledSensor {
        let native_per_pixel =
            (self.native_width as f64 * self.native_height as f64) / (width as f64 * height as f64);
        // Image-plane illuminance from a scene of luminance L: E = π·T·L / (4 N²) (the camera
        // equation for a distant scene).
        let lux_per_nit = PI * lens.lens_transmission / (4.0 * lens.f_number * lens.f_number);
        let pixel_area_m2 = (self.pixel_um * 1e-6).powi(2);
        let electrons_per_nit_s = lux_per_nit
            * lens.photons_per_lux_s_m2
            * pixel_area_m2
            * self.quantum_efficiency
            * native_per_pixel;
        let adc_max = (1u32 << self.adc_bits) - 1;
        ScaledSensor {
            native_per_pixel,
            electrons_per_nit_s,
            full_well_e: self.saturation_e * native_per_pixel,
            read_noise_e: self.dark_noise_e * native_per_pixel.sqrt(),
            dark_current_e_s: lens.dark_current_e_s * native_per_pixel,
            electrons_per_dn: self.saturation_e * native_per_pixel / adc_max as f64,
            adc_max,
        }
    }
}

/// Luminous intensity on the axis of an LED whose beam falls off as cos^n: the flux Φ spreads
/// over the hemisphere as I₀·cos^n θ, so I₀ = Φ (n + 1) / 2π.
pub fn led_axial_cd(flux_lm: f64, optic_efficiency: f64, cos_power: u32) -> f64 {
    flux_lm * optic_efficiency * (cos_power as f64 + 1.0) / (2.0 * PI)
}

/// Full width at half maximum of a cos^n beam, degrees.
pub fn beam_fwhm_deg(cos_power: u32) -> f64 {
    2.0 * 0.5f64.powf(1.0 / cos_power as f64).acos().to_degrees()
}

/// Illuminance on the pipe wall `x_m` in from an opening of radius `radius_m` that shows a
/// luminance `opening_nit`: the opening subtends Ω = π a² / (x² + a²) and its light meets the
/// wall at grazing incidence, cos ≈ a / x (at most 1 near the mouth). Direct light only.
pub fn wall_lux_from_opening(opening_nit: f64, radius_m: f64, x_m: f64) -> f64 {
    let x = x_m.max(0.0);
    let solid_angle = PI * radius_m * radius_m / (x * x + radius_m * radius_m);
    let cos_incidence = if x > radius_m { radius_m / x } else { 1.0 };
    opening_nit * solid_angle * cos_incidence
}

/// The wet surface's specular lobe: a GGX (Trowbridge–Reitz) microfacet distribution of roughness
/// `alpha` under a water film's Schlick Fresnel term, with the Kelemen visibility term, scaled
/// by `amplitude` (see [`calibrate_wet_amplitude`]). Directions are unit vectors from the
/// surface point; the result is a BRDF, 1/sr.
pub fn wet_brdf(
    normal: [f64; 3],
    to_light: [f64; 3],
    to_viewer: [f64; 3],
    alpha: f64,
    f0: f64,
) -> f64 {
    let half = normalize([
        to_light[0] + to_viewer[0],
        to_light[1] + to_viewer[1],
        to_light[2] + to_viewer[2],
    ]);
    let n_h = dot(normal, half).max(0.0);
    let l_h = dot(to_light, half).max(MIN_LIGHT_HALF as f64);
    let a2 = alpha * alpha;
    let d = n_h * n_h * (a2 - 1.0) + 1.0;
    let distribution = a2 / (PI * d * d);
    let fresnel = f0 + (1.0 - f0) * (1.0 - l_h).powi(5);
    fresnel * distribution / (4.0 * l_h * l_h)
}

/// Floor of the cosine between the light and the half vector: keeps the visibility term finite
/// when light and viewer face each other across a grazing surface.
pub const MIN_LIGHT_HALF: f32 = 0.05;

/// The reduced luminance coefficient r(β = 0, tan γ) of a surface with diffuse albedo `albedo`
/// and a wet lobe (`amplitude`·[`wet_brdf`]), as road-surface photometry measures it: the
/// observer 1° above the surface, the light in the plane of observation, beyond the point, at
/// γ from the vertical. r = q·cos³γ, q the luminance coefficient.
fn reduced_luminance_coefficient(
    albedo: f64,
    amplitude: f64,
    alpha: f64,
    f0: f64,
    tan_gamma: f64,
) -> f64 {
    let gamma = tan_gamma.atan();
    let normal = [0.0, 0.0, 1.0];
    let observer = 1f64.to_radians();
    let to_viewer = [-observer.cos(), 0.0, observer.sin()];
    let to_light = [gamma.sin(), 0.0, gamma.cos()];
    let q = albedo / PI + amplitude * wet_brdf(normal, to_light, to_viewer, alpha, f0);
    q * gamma.cos().powi(3)
}

/// CIE 144's specular factor S1 = r(0, 2) / r(0, 0) of such a surface.
pub fn specular_factor_s1(albedo: f64, amplitude: f64, alpha: f64, f0: f64) -> f64 {
    reduced_luminance_coefficient(albedo, amplitude, alpha, f0, 2.0)
        / reduced_luminance_coefficient(albedo, amplitude, alpha, f0, 0.0)
}

/// The lobe amplitude that gives a soaked surface of diffuse albedo `albedo` the specular factor
/// `s1` (CIE 144:2001 classes wet road surfaces W1–W4 by S1 from below 4.5 to 12). S1 is a
/// ratio of two terms linear in the amplitude, so it is solved directly. `None` if no positive
/// amplitude reaches `s1` with this roughness.
pub fn calibrate_wet_amplitude(s1: f64, albedo: f64, alpha: f64, f0: f64) -> Option<f64> {
    let cos3 = (2f64.atan().cos()).powi(3);
    let diffuse = albedo / PI;
    let lobe = |tan_gamma: f64| {
        (reduced_luminance_coefficient(albedo, 1.0, alpha, f0, tan_gamma)
            - reduced_luminance_coefficient(albedo, 0.0, alpha, f0, tan_gamma))
            / (tan_gamma.atan().cos().powi(3))
    };
    let (grazing, overhead) = (lobe(2.0), lobe(0.0));
    // (d + k·g)·c³ = S1·(d + k·o)  ⇒  k = d (S1 − c³) / (g c³ − S1 o)
    let denominator = grazing * cos3 - s1 * overhead;
    let amplitude = diffuse * (s1 - cos3) / denominator;
    (denominator > 0.0 && amplitude > 0.0).then_some(amplitude)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = dot(v, v).sqrt().max(1e-12);
    [v[0] / n, v[1] / n, v[2] / n]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lambertian_surface_has_the_specular_factor_of_a_dry_road_and_the_calibrated_lobe_the_target(
    ) {
        // CIE 144: dry classes R1/C1 have S1 < 0.4; a Lambertian surface has cos³(atan 2).
        let dry = specular_factor_s1(0.31, 0.0, 0.25, water_f0(1.333));
        assert!((dry - 0.0894).abs() < 1e-3 && dry < 0.4, "{dry}");
        let f0 = water_f0(1.333);
        assert!((f0 - 0.0204).abs() < 1e-4, "{f0}");
        let wet_albedo = 0.31 * (1.0 - WET_DARKENING as f64);
        for target in [4.5, 8.0, 12.0] {
            let k = calibrate_wet_amplitude(target, wet_albedo, 0.25, f0).expect("reachable");
            let s1 = specular_factor_s1(wet_albedo, k, 0.25, f0);
            assert!((s1 - target).abs() < 1e-9 * target, "{s1} vs {target}");
        }
    }

    #[test]
    fn the_sensor_scales_to_the_frame_size_and_the_camera_equation_holds() {
        let lens = LensAndLight {
            f_number: 2.0,
            lens_transmission: 0.9,
            photons_per_lux_s_m2: PHOTONS_PER_LUX_S_M2_555NM,
            dark_current_e_s: 0.0,
        };
        let native = BFS_U3_16S2M.scaled(1440, 1080, &lens);
        assert_eq!(native.native_per_pixel, 1.0);
        assert_eq!(native.full_well_e, 10_500.0);
        // π·0.9/16 lx per cd/m² · 4.09e15 photons · (3.45 µm)² · 0.63
        let expected = PI * 0.9 / 16.0 * 4.0908e15 * 3.45e-6 * 3.45e-6 * 0.63;
        assert!((native.electrons_per_nit_s / expected - 1.0).abs() < 1e-3);
        let small = BFS_U3_16S2M.scaled(640, 480, &lens);
        assert!((small.native_per_pixel - 5.0625).abs() < 1e-9);
        assert!((small.read_noise_e - 3.0 * 5.0625f64.sqrt()).abs() < 1e-9);
        assert!((small.electrons_per_nit_s / native.electrons_per_nit_s - 5.0625).abs() < 1e-9);
        assert_eq!(small.adc_max, 4095);
    }

    #[test]
    fn daylight_in_the_pipe_matches_the_geometric_estimate() {
        // simulator-physics.md §2: 10 klx outside, wall ≈ 1.3 lx 10 m in, ≈ 0.03 lx 33 m in
        // (one end, the full sky seen through the mouth).
        let sky = 10_000.0 / PI;
        let at_10 = wall_lux_from_opening(sky, 0.5, 10.0);
        let at_33 = wall_lux_from_opening(sky, 0.5, 33.0);
        assert!((0.9..1.5).contains(&at_10), "{at_10}");
        assert!((0.02..0.04).contains(&at_33), "{at_33}");
        // At the mouth the wall sees half the sky: E = π L / 2.
        let mouth = wall_lux_from_opening(sky, 0.5, 0.5);
        assert!((mouth / 5_000.0 - 1.0).abs() < 1e-9, "{mouth}");
    }

    #[test]
    fn a_cos4_beam_is_the_65_degree_optic() {
        assert!(
            (beam_fwhm_deg(4) - 65.5).abs() < 0.1,
            "{}",
            beam_fwhm_deg(4)
        );
        let axial = led_axial_cd(6000.0, 0.91, 4);
        assert!((axial - 4345.0).abs() < 1.0, "{axial}");
    }
}
