//! Calendar dates of log times (UTC, proleptic Gregorian), for the results table and the
//! fleet history: `2026-11-02` and `2026-11-02T08:00:00.000Z`. Pure arithmetic, no clock and
//! no time-zone database.

const NS_PER_DAY: i64 = 86_400_000_000_000;

/// (year, month, day) of a day count from 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// Day count from 1970-01-01 of a date (`days_from_civil`).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = if m > 2 { m - 3 } else { m + 9 };
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// `YYYY-MM-DD` of a time in ns since the epoch (UTC).
pub fn date(ns: i64) -> String {
    let (y, m, d) = civil_from_days(ns.div_euclid(NS_PER_DAY));
    format!("{y:04}-{m:02}-{d:02}")
}

/// RFC 3339 UTC with milliseconds: `2026-11-02T08:00:00.000Z`.
pub fn timestamp(ns: i64) -> String {
    let in_day = ns.rem_euclid(NS_PER_DAY);
    let ms = in_day / 1_000_000;
    format!(
        "{}T{:02}:{:02}:{:02}.{:03}Z",
        date(ns),
        ms / 3_600_000,
        ms / 60_000 % 60,
        ms / 1000 % 60,
        ms % 1000
    )
}

/// Midnight (UTC) of a `YYYY-MM-DD` date, ns since the epoch; None if it is not one.
pub fn parse_date(s: &str) -> Option<i64> {
    let b = s.as_bytes();
    if b.len() != 10 || b[4] != b'-' || b[7] != b'-' {
        return None;
    }
    let num = |r: std::ops::Range<usize>| -> Option<i64> {
        let t = s.get(r)?;
        t.bytes()
            .all(|c| c.is_ascii_digit())
            .then(|| t.parse().ok())?
    };
    let (y, m, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    let days = days_from_civil(y, m, d);
    // Rejects 2026-02-30 and the like: the day must map back to itself.
    (civil_from_days(days) == (y, m, d)).then_some(days * NS_PER_DAY)
}

/// One day in ns.
pub const DAY_NS: i64 = NS_PER_DAY;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_round_trip_and_match_known_epochs() {
        // 1_765_584_000 s is 2025-12-13T00:00:00Z (the simulator's default start).
        assert_eq!(date(1_765_584_000_000_000_000), "2025-12-13");
        assert_eq!(date(0), "1970-01-01");
        assert_eq!(date(-1), "1969-12-31");
        // 2024-02-29T12:34:56.789Z = 1709210096.789 s.
        assert_eq!(
            timestamp(1_709_210_096_789_000_000),
            "2024-02-29T12:34:56.789Z"
        );
        for s in ["2026-11-02", "2000-02-29", "1999-12-31", "2100-03-01"] {
            assert_eq!(date(parse_date(s).unwrap()), s);
        }
        for bad in [
            "2026-02-30",
            "2026-13-01",
            "2026-1-01",
            "20261102",
            "2026-11-0x",
        ] {
            assert_eq!(parse_date(bad), None, "{bad}");
        }
    }
}
