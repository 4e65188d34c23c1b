//! WGS-84 geodesy for GPS fixes: geodetic (latitude, longitude, ellipsoidal height) → ECEF →
//! local east-north-up (ENU) on the tangent plane at a reference point, and back. Exact
//! closed forms (no flat-earth approximation); the inverse uses Bowring's iteration, which
//! converges to well below a micrometre in two or three steps for any point near the
//! surface.
//!
//! Pure: no I/O.

/// WGS-84 semi-major axis, m.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared, e² = f(2 − f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A geodetic position: latitude and longitude in degrees, height above the ellipsoid in m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geodetic {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl Geodetic {
    pub fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Geodetic {
        Geodetic {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    /// Whether latitude and longitude are finite and in range and the height finite.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && self.alt_m.is_finite()
            && self.lat_deg.abs() <= 90.0
            && self.lon_deg.abs() <= 360.0
    }
}

/// Earth-centred, earth-fixed coordinates of a geodetic position, m.
pub fn geodetic_to_ecef(p: &Geodetic) -> [f64; 3] {
    let (sl, cl) = p.lat_deg.to_radians().sin_cos();
    let (so, co) = p.lon_deg.to_radians().sin_cos();
    // Prime vertical radius of curvature.
    let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
    [
        (n + p.alt_m) * cl * co,
        (n + p.alt_m) * cl * so,
        (n * (1.0 - WGS84_E2) + p.alt_m) * sl,
    ]
}

/// Geodetic position of an ECEF point (Bowring's iteration on the parametric latitude).
pub fn ecef_to_geodetic(x: [f64; 3]) -> Geodetic {
    let (a, e2) = (WGS84_A, WGS84_E2);
    let b = a * (1.0 - WGS84_F);
    let ep2 = (a * a - b * b) / (b * b);
    let p = x[0].hypot(x[1]);
    let lon = x[1].atan2(x[0]);
    // Initial parametric latitude, then iterate the geodetic latitude.
    let mut beta = (x[2] * a).atan2(p * b);
    let mut lat = 0.0;
    for _ in 0..5 {
        let (sb, cb) = beta.sin_cos();
        lat = (x[2] + ep2 * b * sb.powi(3)).atan2(p - e2 * a * cb.powi(3));
        let next = ((1.0 - WGS84_F) * lat.sin()).atan2(lat.cos());
        if (next - beta).abs() < 1e-15 {
            break;
        }
        beta = next;
    }
    let (sl, cl) = lat.sin_cos();
    let n = a / (1.0 - e2 * sl * sl).sqrt();
    // Height: the better conditioned of the two forms.
    let alt = if cl.abs() > 1e-3 {
        p / cl - n
    } else {
        x[2] / sl - n * (1.0 - e2)
    };
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        alt_m: alt,
    }
}

/// A local east-north-up frame: its origin and the rotation from ECEF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnuFrame {
    pub origin: Geodetic,
    origin_ecef: [f64; 3],
    /// Rows: east, north, up unit vectors in ECEF.
    rot: [[f64; 3]; 3],
}

impl EnuFrame {
    /// The tangent-plane frame at `origin`.
    pub fn new(origin: Geodetic) -> EnuFrame {
        let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
        let (so, co) = origin.lon_deg.to_radians().sin_cos();
        EnuFrame {
            origin,
            origin_ecef: geodetic_to_ecef(&origin),
            rot: [
                [-so, co, 0.0],
                [-sl * co, -sl * so, cl],
                [cl * co, cl * so, sl],
            ],
        }
    }

    /// ENU coordinates (east, north, up; m) of an ECEF point.
    pub fn from_ecef(&self, x: [f64; 3]) -> [f64; 3] {
        let d = [
            x[0] - self.origin_ecef[0],
            x[1] - self.origin_ecef[1],
            x[2] - self.origin_ecef[2],
        ];
        let r = &self.rot;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }

    /// ECEF point of ENU coordinates.
    pub fn to_ecef(&self, enu: [f64; 3]) -> [f64; 3] {
        let r = &self.rot;
        let mut x = self.origin_ecef;
        for (i, xi) in x.iter_mut().enumerate() {
            *xi += r[0][i] * enu[0] + r[1][i] * enu[1] + r[2][i] * enu[2];
        }
        x
    }

    /// ENU coordinates of a geodetic position.
    pub fn enu(&self, p: &Geodetic) -> [f64; 3] {
        self.from_ecef(geodetic_to_ecef(p))
    }

    /// Geodetic position of ENU coordinates.
    pub fn geodetic(&self, enu: [f64; 3]) -> Geodetic {
        ecef_to_geodetic(self.to_ecef(enu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ecef_by_hand() {
        // On the equator at the prime meridian: (a + h, 0, 0).
        let x = geodetic_to_ecef(&Geodetic::new(0.0, 0.0, 10.0));
        assert!((x[0] - (WGS84_A + 10.0)).abs() < 1e-9 && x[1].abs() < 1e-9 && x[2].abs() < 1e-9);
        // At the pole: z = b = a(1 − f).
        let x = geodetic_to_ecef(&Geodetic::new(90.0, 0.0, 0.0));
        assert!((x[2] - WGS84_A * (1.0 - WGS84_F)).abs() < 1e-6, "{}", x[2]);
        // 90° east on the equator: (0, a, 0).
        let x = geodetic_to_ecef(&Geodetic::new(0.0, 90.0, 0.0));
        assert!(x[0].abs() < 1e-6 && (x[1] - WGS84_A).abs() < 1e-9);
        // 45° N, 0° E by hand: N = a/√(1 − e²/2), x = N cos45, z = N(1 − e²) sin45.
        let n = WGS84_A / (1.0 - WGS84_E2 / 2.0).sqrt();
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let x = geodetic_to_ecef(&Geodetic::new(45.0, 0.0, 0.0));
        assert!((x[0] - n * s).abs() < 1e-6 && (x[2] - n * (1.0 - WGS84_E2) * s).abs() < 1e-6);
    }

    #[test]
    fn enu_by_hand() {
        let f = EnuFrame::new(Geodetic::new(0.0, 0.0, 0.0));
        // 1 m up at the origin is +x in ECEF; a point 100 m east is +y.
        let e = f.from_ecef([WGS84_A + 1.0, 100.0, 0.0]);
        assert!((e[0] - 100.0).abs() < 1e-9 && e[1].abs() < 1e-9 && (e[2] - 1.0).abs() < 1e-9);
        // One arc-second of latitude at the equator is M·π/648000 with M = a(1 − e²).
        let m = WGS84_A * (1.0 - WGS84_E2);
        let e = f.enu(&Geodetic::new(1.0 / 3600.0, 0.0, 0.0));
        let want = m * std::f64::consts::PI / 648_000.0;
        assert!((e[1] - want).abs() < 1e-6, "{} vs {want}", e[1]);
        assert!(e[0].abs() < 1e-9);
    }

    #[test]
    fn round_trips() {
        for &(lat, lon, h) in &[
            (48.137, 11.575, 520.0),
            (-33.9, 151.2, 0.0),
            (89.9, -170.0, 30.0),
            (0.0, 179.9, -50.0),
        ] {
            let o = Geodetic::new(lat, lon, h);
            let g = ecef_to_geodetic(geodetic_to_ecef(&o));
            assert!((g.lat_deg - lat).abs() < 1e-11 && (g.lon_deg - lon).abs() < 1e-11);
            assert!((g.alt_m - h).abs() < 1e-6, "{g:?}");
            let f = EnuFrame::new(o);
            for enu in [[120.0, -340.0, 0.0], [-2000.0, 1500.0, 3.0]] {
                let back = f.enu(&f.geodetic(enu));
                for k in 0..3 {
                    assert!((back[k] - enu[k]).abs() < 1e-6, "{back:?} vs {enu:?}");
                }
            }
        }
    }
}
