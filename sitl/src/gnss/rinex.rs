//! RINEX 2.10 readers: observation files (`.yyo`) and GPS navigation files
//! (`.yyn`), as specified in "RINEX: The Receiver Independent Exchange
//! Format Version 2.10" (Gurtner, 2002).
//!
//! Role: turn real receiver data into typed records for the single-point
//! solution in [`super::spp`]. Pure parsers over `&str` plus thin file readers.
//!
//! Invariants: every parse error names its 1-based line number; times are
//! GPS time (the observation header's `TIME OF FIRST OBS` time system must be
//! GPS or blank); blank observation fields are `None`; navigation numbers
//! accept Fortran `D` exponents. Event records (flags 2–5) are skipped with
//! their header lines; cycle-slip records (flag 6) are skipped too.

use nalgebra::Vector3;
use std::path::Path;

/// Seconds in a GPS week.
pub const WEEK_S: f64 = 604_800.0;
/// Days from 1970-01-01 to the GPS epoch 1980-01-06.
const GPS_EPOCH_DAYS_SINCE_1970: i64 = 3_657;

/// A RINEX reading error.
#[derive(Debug, thiserror::Error)]
pub enum RinexError {
    #[error("cannot read {path}: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("{file}: line {line}: {reason}")]
    Parse {
        file: &'static str,
        line: usize,
        reason: String,
    },
}

/// A civil date-time in GPS time, as written in the file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Epoch {
    pub year: i32,
    pub month: u32,
    pub day: u32,
    pub hour: u32,
    pub minute: u32,
    pub second: f64,
}

impl Epoch {
    /// Seconds since the GPS epoch (1980-01-06T00:00:00 GPS).
    pub fn gps_seconds(&self) -> f64 {
        let days = days_from_civil(self.year, self.month, self.day) - GPS_EPOCH_DAYS_SINCE_1970;
        days as f64 * 86_400.0
            + f64::from(self.hour) * 3_600.0
            + f64::from(self.minute) * 60.0
            + self.second
    }

    /// ISO-8601 form in the GPS time scale, rounded to the millisecond, e.g.
    /// `2005-04-02T00:00:30.000` (no zone suffix: GPS time is not UTC).
    /// Rounding carries into minutes, hours and days (59.9996 s → next minute).
    pub fn iso8601(&self) -> String {
        let days = days_from_civil(self.year, self.month, self.day);
        let ms_of_day =
            ((f64::from(self.hour) * 3_600.0 + f64::from(self.minute) * 60.0 + self.second)
                * 1_000.0)
                .round() as i64;
        let days = days + ms_of_day.div_euclid(86_400_000);
        let ms = ms_of_day.rem_euclid(86_400_000);
        let (y, m, d) = civil_from_days(days);
        format!(
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}",
            ms / 3_600_000,
            ms / 60_000 % 60,
            ms / 1_000 % 60,
            ms % 1_000
        )
    }
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (the inverse
/// of [`days_from_civil`]).
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (the standard
/// era-based civil-to-days formula).
fn days_from_civil(y: i32, m: u32, d: u32) -> i64 {
    let y = i64::from(y) - i64::from(m <= 2);
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(m);
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Observation file header (the parts the solver needs).
#[derive(Debug, Clone, PartialEq)]
pub struct ObsHeader {
    pub version: f64,
    pub marker_name: String,
    /// `APPROX POSITION XYZ`, ECEF metres.
    pub approx_pos_ecef_m: Option<Vector3<f64>>,
    /// `# / TYPES OF OBSERV`, e.g. `["L1", "C1", "L2", "P2"]`.
    pub obs_types: Vec<String>,
    pub interval_s: Option<f64>,
}

/// One satellite's observations at an epoch, in the header's type order.
#[derive(Debug, Clone, PartialEq)]
pub struct SatObs {
    /// System letter: `G` GPS (blank in the file means GPS), `R`, `S`, `E` …
    pub system: char,
    pub prn: u8,
    pub values: Vec<Option<f64>>,
}

/// One observation epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsEpoch {
    /// Receiver time of reception (GPS time scale, includes the receiver clock error).
    pub epoch: Epoch,
    /// Epoch flag (0 OK, 1 power failure before this epoch).
    pub flag: u8,
    pub sats: Vec<SatObs>,
    /// 1-based line of the epoch record, for messages.
    pub line: usize,
}

/// A parsed observation file.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsFile {
    pub header: ObsHeader,
    pub epochs: Vec<ObsEpoch>,
}

impl ObsFile {
    /// Index of observation type `ty` (e.g. `"C1"`).
    pub fn obs_index(&self, ty: &str) -> Option<usize> {
        self.header.obs_types.iter().position(|t| t == ty)
    }
}

/// One GPS broadcast ephemeris record (IS-GPS-200 subframes 1–3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsEphemeris {
    pub prn: u8,
    /// Time of clock t_oc.
    pub toc: Epoch,
    /// t_oc, seconds since the GPS epoch.
    pub toc_gps_s: f64,
    pub af0_s: f64,
    pub af1_s_per_s: f64,
    pub af2_s_per_s2: f64,
    pub iode: f64,
    pub crs_m: f64,
    pub delta_n_rad_s: f64,
    pub m0_rad: f64,
    pub cuc_rad: f64,
    pub e: f64,
    pub cus_rad: f64,
    pub sqrt_a_sqrt_m: f64,
    /// t_oe, seconds of the GPS week `week`.
    pub toe_sow_s: f64,
    pub cic_rad: f64,
    pub omega0_rad: f64,
    pub cis_rad: f64,
    pub i0_rad: f64,
    pub crc_m: f64,
    pub omega_rad: f64,
    pub omega_dot_rad_s: f64,
    pub idot_rad_s: f64,
    /// GPS week of t_oe (continuous, not mod 1024).
    pub week: f64,
    pub accuracy_m: f64,
    pub health: f64,
    pub tgd_s: f64,
    pub iodc: f64,
    pub transmission_sow_s: f64,
    pub fit_interval_h: f64,
}

impl GpsEphemeris {
    /// t_oe, seconds since the GPS epoch.
    pub fn toe_gps_s(&self) -> f64 {
        self.week * WEEK_S + self.toe_sow_s
    }
}

/// Klobuchar coefficients from the navigation header (`ION ALPHA`/`ION BETA`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IonoCoefficients {
    /// α0..α3: s, s/semicircle, s/semicircle², s/semicircle³.
    pub alpha: [f64; 4],
    /// β0..β3: s, s/semicircle, s/semicircle², s/semicircle³.
    pub beta: [f64; 4],
}

/// A parsed GPS navigation file.
#[derive(Debug, Clone, PartialEq)]
pub struct NavFile {
    pub version: f64,
    pub iono: Option<IonoCoefficients>,
    pub ephemerides: Vec<GpsEphemeris>,
}

impl NavFile {
    /// The healthy ephemeris of `prn` with t_oe nearest `t_gps_s`, within
    /// `max_age_s`.
    pub fn select(&self, prn: u8, t_gps_s: f64, max_age_s: f64) -> Option<&GpsEphemeris> {
        self.ephemerides
            .iter()
            .filter(|e| e.prn == prn && e.health == 0.0)
            .map(|e| ((e.toe_gps_s() - t_gps_s).abs(), e))
            .filter(|(age, _)| *age <= max_age_s)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, e)| e)
    }
}

fn read(path: &Path) -> Result<String, RinexError> {
    std::fs::read_to_string(path).map_err(|err| RinexError::Io {
        path: path.display().to_string(),
        err,
    })
}

/// Read and parse an observation file.
///
/// # Errors
/// I/O failure or any parse error of [`parse_obs`].
pub fn read_obs_file(path: &Path) -> Result<ObsFile, RinexError> {
    parse_obs(&read(path)?)
}

/// Read and parse a GPS navigation file.
///
/// # Errors
/// I/O failure or any parse error of [`parse_nav`].
pub fn read_nav_file(path: &Path) -> Result<NavFile, RinexError> {
    parse_nav(&read(path)?)
}

/// Column slice `[a, b)` of a line, shorter lines padded with blanks.
fn cols(line: &str, a: usize, b: usize) -> &str {
    let n = line.len();
    if a >= n {
        return "";
    }
    line.get(a..b.min(n)).unwrap_or("")
}

/// The header label (columns 61–80).
fn label(line: &str) -> &str {
    cols(line, 60, 80).trim()
}

struct Ctx {
    file: &'static str,
}

impl Ctx {
    fn err(&self, line: usize, reason: impl Into<String>) -> RinexError {
        RinexError::Parse {
            file: self.file,
            line,
            reason: reason.into(),
        }
    }

    fn float(&self, line: usize, field: &str, what: &str) -> Result<f64, RinexError> {
        let s = field.trim();
        if s.is_empty() {
            return Ok(0.0);
        }
        let v: f64 = s
            .replace(['D', 'd'], "E")
            .parse()
            .map_err(|_| self.err(line, format!("{what}: not a number: {s:?}")))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(line, format!("{what}: not finite: {s:?}")))
        }
    }

    fn int(&self, line: usize, field: &str, what: &str) -> Result<u32, RinexError> {
        let s = field.trim();
        s.parse()
            .map_err(|_| self.err(line, format!("{what}: not an integer: {s:?}")))
    }

    #[allow(clippy::too_many_arguments)]
    fn epoch(
        &self,
        line: usize,
        yy: &str,
        mo: &str,
        dd: &str,
        hh: &str,
        mi: &str,
        ss: &str,
    ) -> Result<Epoch, RinexError> {
        let y = self.int(line, yy, "year")?;
        let year = if y < 80 {
            2000 + y
        } else if y < 100 {
            1900 + y
        } else {
            y
        };
        let e = Epoch {
            year: i32::try_from(year).map_err(|_| self.err(line, "year out of range"))?,
            month: self.int(line, mo, "month")?,
            day: self.int(line, dd, "day")?,
            hour: self.int(line, hh, "hour")?,
            minute: self.int(line, mi, "minute")?,
            second: self.float(line, ss, "second")?,
        };
        if !(1..=12).contains(&e.month)
            || !(1..=31).contains(&e.day)
            || e.hour > 24
            || e.minute > 59
            || !(0.0..61.0).contains(&e.second)
        {
            return Err(self.err(line, format!("epoch out of range: {e:?}")));
        }
        Ok(e)
    }
}

/// Parse a RINEX 2.x observation file.
///
/// # Errors
/// A missing or wrong `RINEX VERSION / TYPE`, a non-GPS time system, a
/// malformed header field, epoch line or observation, or a truncated file;
/// each names its line.
pub fn parse_obs(text: &str) -> Result<ObsFile, RinexError> {
    let cx = Ctx {
        file: "observation",
    };
    let lines: Vec<&str> = text.lines().collect();
    let mut header = ObsHeader {
        version: 0.0,
        marker_name: String::new(),
        approx_pos_ecef_m: None,
        obs_types: Vec::new(),
        interval_s: None,
    };
    let mut n_types = 0usize;
    let mut i = 0;
    let mut ended = false;
    while i < lines.len() {
        let line = lines[i];
        let ln = i + 1;
        i += 1;
        match label(line) {
            "RINEX VERSION / TYPE" => {
                header.version = cx.float(ln, cols(line, 0, 9), "version")?;
                if !(2.0..3.0).contains(&header.version) {
                    return Err(cx.err(ln, format!("RINEX version {} is not 2.x", header.version)));
                }
                if cols(line, 20, 21) != "O" {
                    return Err(cx.err(ln, "not an observation file (type is not O)"));
                }
            }
            "MARKER NAME" => header.marker_name = cols(line, 0, 60).trim().to_owned(),
            "APPROX POSITION XYZ" => {
                header.approx_pos_ecef_m = Some(Vector3::new(
                    cx.float(ln, cols(line, 0, 14), "approx X")?,
                    cx.float(ln, cols(line, 14, 28), "approx Y")?,
                    cx.float(ln, cols(line, 28, 42), "approx Z")?,
                ));
            }
            "# / TYPES OF OBSERV" => {
                let c = cols(line, 0, 6).trim();
                if !c.is_empty() {
                    n_types = cx.int(ln, c, "number of observation types")? as usize;
                }
                for k in 0..9 {
                    let t = cols(line, 6 + 6 * k, 12 + 6 * k).trim();
                    if !t.is_empty() && header.obs_types.len() < n_types {
                        header.obs_types.push(t.to_owned());
                    }
                }
            }
            "INTERVAL" => header.interval_s = Some(cx.float(ln, cols(line, 0, 10), "interval")?),
            "TIME OF FIRST OBS" => {
                let sys = cols(line, 48, 51).trim();
                if !(sys.is_empty() || sys == "GPS") {
                    return Err(cx.err(ln, format!("time system {sys:?} is not GPS")));
                }
            }
            "END OF HEADER" => {
                ended = true;
                break;
            }
            _ => {}
        }
    }
    if !ended {
        return Err(cx.err(lines.len(), "no END OF HEADER"));
    }
    if header.version == 0.0 {
        return Err(cx.err(1, "no RINEX VERSION / TYPE line"));
    }
    if header.obs_types.len() != n_types || n_types == 0 {
        return Err(cx.err(
            i,
            format!(
                "# / TYPES OF OBSERV lists {} types, header says {n_types}",
                header.obs_types.len()
            ),
        ));
    }
    let lines_per_sat = n_types.div_ceil(5);
    let mut epochs = Vec::new();
    while i < lines.len() {
        let line = lines[i];
        let ln = i + 1;
        i += 1;
        if line.trim().is_empty() {
            continue;
        }
        let flag_s = cols(line, 28, 29).trim();
        let flag = if flag_s.is_empty() {
            0
        } else {
            cx.int(ln, flag_s, "epoch flag")?
        };
        let n = cx.int(ln, cols(line, 29, 32), "number of satellites")? as usize;
        if (2..=5).contains(&flag) {
            // Event: `n` header/comment lines follow.
            i += n;
            continue;
        }
        if flag > 6 {
            return Err(cx.err(ln, format!("epoch flag {flag} is not 0..=6")));
        }
        let epoch = cx.epoch(
            ln,
            cols(line, 0, 3),
            cols(line, 3, 6),
            cols(line, 6, 9),
            cols(line, 9, 12),
            cols(line, 12, 15),
            cols(line, 15, 26),
        )?;
        // Satellite list: 12 per line, continued on following lines.
        let mut ids = Vec::with_capacity(n);
        let mut cur = line;
        let mut cur_ln = ln;
        for k in 0..n {
            let slot = k % 12;
            if k > 0 && slot == 0 {
                cur = lines
                    .get(i)
                    .copied()
                    .ok_or_else(|| cx.err(cur_ln, "truncated satellite list"))?;
                cur_ln = i + 1;
                i += 1;
            }
            let s = cols(cur, 32 + 3 * slot, 35 + 3 * slot);
            let sys = s.chars().next().unwrap_or(' ');
            let sys = if sys == ' ' { 'G' } else { sys };
            let prn = cx.int(cur_ln, cols(s, 1, 3), "satellite number")?;
            let prn = u8::try_from(prn).map_err(|_| cx.err(cur_ln, "satellite number > 255"))?;
            ids.push((sys, prn));
        }
        let mut sats = Vec::with_capacity(n);
        for (sys, prn) in ids {
            let mut values = Vec::with_capacity(n_types);
            for _ in 0..lines_per_sat {
                let obs_line = lines
                    .get(i)
                    .copied()
                    .ok_or_else(|| cx.err(i, format!("truncated observations of {sys}{prn:02}")))?;
                let obs_ln = i + 1;
                i += 1;
                for f in 0..5 {
                    if values.len() == n_types {
                        break;
                    }
                    let field = cols(obs_line, 16 * f, 16 * f + 14);
                    values.push(if field.trim().is_empty() {
                        None
                    } else {
                        Some(cx.float(obs_ln, field, "observation")?)
                    });
                }
            }
            sats.push(SatObs {
                system: sys,
                prn,
                values,
            });
        }
        if flag == 6 {
            continue;
        }
        epochs.push(ObsEpoch {
            epoch,
            flag: u8::try_from(flag).unwrap_or(0),
            sats,
            line: ln,
        });
    }
    Ok(ObsFile { header, epochs })
}

/// Parse a RINEX 2.x GPS navigation file.
///
/// # Errors
/// A missing or wrong `RINEX VERSION / TYPE`, a malformed header or record
/// field, or a truncated record; each names its line.
pub fn parse_nav(text: &str) -> Result<NavFile, RinexError> {
    let cx = Ctx { file: "navigation" };
    let lines: Vec<&str> = text.lines().collect();
    let mut version = 0.0;
    let (mut alpha, mut beta) = (None, None);
    let mut i = 0;
    let mut ended = false;
    while i < lines.len() {
        let line = lines[i];
        let ln = i + 1;
        i += 1;
        match label(line) {
            "RINEX VERSION / TYPE" => {
                version = cx.float(ln, cols(line, 0, 9), "version")?;
                if !(2.0..3.0).contains(&version) {
                    return Err(cx.err(ln, format!("RINEX version {version} is not 2.x")));
                }
                if cols(line, 20, 21) != "N" {
                    return Err(cx.err(ln, "not a GPS navigation file (type is not N)"));
                }
            }
            l @ ("ION ALPHA" | "ION BETA") => {
                let mut v = [0.0; 4];
                for (k, x) in v.iter_mut().enumerate() {
                    *x = cx.float(ln, cols(line, 2 + 12 * k, 14 + 12 * k), l)?;
                }
                if l == "ION ALPHA" {
                    alpha = Some(v);
                } else {
                    beta = Some(v);
                }
            }
            "END OF HEADER" => {
                ended = true;
                break;
            }
            _ => {}
        }
    }
    if !ended {
        return Err(cx.err(lines.len(), "no END OF HEADER"));
    }
    if version == 0.0 {
        return Err(cx.err(1, "no RINEX VERSION / TYPE line"));
    }
    let iono = match (alpha, beta) {
        (Some(alpha), Some(beta)) => Some(IonoCoefficients { alpha, beta }),
        _ => None,
    };
    let mut ephemerides = Vec::new();
    while i < lines.len() {
        let line = lines[i];
        let ln = i + 1;
        if line.trim().is_empty() {
            i += 1;
            continue;
        }
        if i + 8 > lines.len() {
            return Err(cx.err(ln, "truncated ephemeris record (needs 8 lines)"));
        }
        let prn = cx.int(ln, cols(line, 0, 2), "PRN")?;
        let prn = u8::try_from(prn).map_err(|_| cx.err(ln, "PRN > 255"))?;
        let toc = cx.epoch(
            ln,
            cols(line, 2, 5),
            cols(line, 5, 8),
            cols(line, 8, 11),
            cols(line, 11, 14),
            cols(line, 14, 17),
            cols(line, 17, 22),
        )?;
        let mut v = [0.0f64; 31];
        v[0] = cx.float(ln, cols(line, 22, 41), "af0")?;
        v[1] = cx.float(ln, cols(line, 41, 60), "af1")?;
        v[2] = cx.float(ln, cols(line, 60, 79), "af2")?;
        for r in 0..7 {
            let l = lines[i + 1 + r];
            for k in 0..4 {
                let idx = 3 + 4 * r + k;
                if idx < v.len() {
                    v[idx] =
                        cx.float(i + 2 + r, cols(l, 3 + 19 * k, 22 + 19 * k), "orbit field")?;
                }
            }
        }
        i += 8;
        ephemerides.push(GpsEphemeris {
            prn,
            toc,
            toc_gps_s: toc.gps_seconds(),
            af0_s: v[0],
            af1_s_per_s: v[1],
            af2_s_per_s2: v[2],
            iode: v[3],
            crs_m: v[4],
            delta_n_rad_s: v[5],
            m0_rad: v[6],
            cuc_rad: v[7],
            e: v[8],
            cus_rad: v[9],
            sqrt_a_sqrt_m: v[10],
            toe_sow_s: v[11],
            cic_rad: v[12],
            omega0_rad: v[13],
            cis_rad: v[14],
            i0_rad: v[15],
            crc_m: v[16],
            omega_rad: v[17],
            omega_dot_rad_s: v[18],
            idot_rad_s: v[19],
            // v[20]: codes on L2
            week: v[21],
            // v[22]: L2 P data flag
            accuracy_m: v[23],
            health: v[24],
            tgd_s: v[25],
            iodc: v[26],
            transmission_sow_s: v[27],
            fit_interval_h: v[28],
        });
        if !(0.0..1.0).contains(&v[8]) || v[10] <= 0.0 {
            return Err(cx.err(
                ln,
                format!(
                    "PRN {prn}: implausible orbit (e {}, sqrt(A) {})",
                    v[8], v[10]
                ),
            ));
        }
    }
    Ok(NavFile {
        version,
        iono,
        ephemerides,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gps_time_of_known_dates() {
        let e = Epoch {
            year: 1980,
            month: 1,
            day: 6,
            hour: 0,
            minute: 0,
            second: 0.0,
        };
        assert_eq!(e.gps_seconds(), 0.0);
        // 2005-04-02 is GPS week 1316, day 6 (Saturday): sow 518400.
        let e = Epoch {
            year: 2005,
            month: 4,
            day: 2,
            hour: 0,
            minute: 0,
            second: 30.0,
        };
        assert_eq!(e.gps_seconds(), 1316.0 * WEEK_S + 518_430.0);
        assert_eq!(e.iso8601(), "2005-04-02T00:00:30.000");
        let late = Epoch {
            year: 2004,
            month: 12,
            day: 31,
            hour: 23,
            minute: 59,
            second: 59.9996,
        };
        assert_eq!(late.iso8601(), "2005-01-01T00:00:00.000");
        let leap = Epoch {
            year: 2004,
            month: 2,
            day: 29,
            hour: 0,
            minute: 59,
            second: 29.996,
        };
        assert_eq!(leap.iso8601(), "2004-02-29T00:59:29.996");
        for z in [-1000, 0, 12_000, 13_000, 20_000] {
            let (y, m, d) = civil_from_days(z);
            let back = days_from_civil(y as i32, m as u32, d as u32);
            assert_eq!(back, z);
        }
    }

    const OBS: &str =
        "     2.10           OBSERVATION DATA    G (GPS)             RINEX VERSION / TYPE
 -3978242.4348  3382841.1715  3649902.7667                  APPROX POSITION XYZ
     2    C1    P2                                          # / TYPES OF OBSERV
                                                            END OF HEADER
 05  4  2  0  0  0.0000000  0  2G 3G 7
  24801780.917    24801779.3144
  24399954.961
                            4  1
A COMMENT                                                   COMMENT
";

    #[test]
    fn parses_a_small_observation_file() {
        let f = parse_obs(OBS).unwrap();
        assert_eq!(f.header.obs_types, vec!["C1", "P2"]);
        assert_eq!(f.epochs.len(), 1);
        let e = &f.epochs[0];
        assert_eq!(e.sats.len(), 2);
        assert_eq!(e.sats[1].prn, 7);
        assert_eq!(
            e.sats[0].values,
            vec![Some(24801780.917), Some(24801779.314)]
        );
        assert_eq!(e.sats[1].values, vec![Some(24399954.961), None]);
    }

    #[test]
    fn parse_errors_name_the_line() {
        let bad = OBS.replace("24399954.961", "24399x54.961");
        match parse_obs(&bad) {
            Err(RinexError::Parse { line, .. }) => assert_eq!(line, 7),
            other => panic!("{other:?}"),
        }
        let truncated: String = OBS.lines().take(6).collect::<Vec<_>>().join("\n");
        assert!(matches!(
            parse_obs(&truncated),
            Err(RinexError::Parse { line: 6, .. })
        ));
        let nav =
            "     2.10           OBSERVATION DATA    G (GPS)             RINEX VERSION / TYPE\n";
        assert!(matches!(
            parse_nav(nav),
            Err(RinexError::Parse { line: 1, .. })
        ));
    }
}
