//! Several recordings given together: which belong to one session. Files whose time ranges
//! overlap (e.g. the robot's bag and the motion-capture host's bag) or follow each other within
//! [`SPLIT_GAP_NS`] (split bags) are one recording; files far apart in time are separate
//! recordings (pooled or analysed one by one by the caller).

use std::path::PathBuf;

use super::{join, open, IngestError, Recording};

/// Largest gap between the end of one file and the start of the next for them to count as one
/// recording split into several files (a split recorder leaves a gap of about one message
/// period).
pub const SPLIT_GAP_NS: u64 = 5_000_000_000;

/// How the files of one recording relate in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Joined {
    /// One file (or one rosbag2 directory).
    Single,
    /// Time ranges overlap: messages of all files merged into one log-time order.
    Overlapping,
    /// Files follow each other (split recording): read one after the other.
    Consecutive,
    /// Both: some files overlap, others follow.
    Mixed,
}

impl Joined {
    /// A sentence for reports.
    pub fn describe(self, n: usize) -> String {
        match self {
            Joined::Single => "one file".into(),
            Joined::Overlapping => format!(
                "{n} files overlapping in time, read as one recording (messages merged in log-time order)"
            ),
            Joined::Consecutive => {
                format!("{n} files following each other in time (split recording), read as one")
            }
            Joined::Mixed => format!(
                "{n} files overlapping or following each other in time, read as one recording in log-time order"
            ),
        }
    }
}

/// One recording made of one or more of the given paths.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GroupInfo {
    /// The paths, in the order given.
    pub paths: Vec<PathBuf>,
    pub joined: Joined,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
}

/// A recording and how it was put together.
pub struct Grouped {
    pub recording: Recording,
    pub info: GroupInfo,
}

/// Groups time ranges (log time, ns; `None` for a file without messages) into recordings:
/// a range joins the group before it when it starts no later than `gap_ns` after that group's
/// end. Returns the members of each group (ascending, i.e. in the order given) and how they
/// are joined; groups come in time order, files without messages last, each on its own.
pub fn group_by_time(
    ranges: &[(Option<u64>, Option<u64>)],
    gap_ns: u64,
) -> Vec<(Vec<usize>, Joined)> {
    let mut timed: Vec<(u64, u64, usize)> = ranges
        .iter()
        .enumerate()
        .filter_map(|(i, r)| match *r {
            (Some(s), Some(e)) => Some((s, e.max(s), i)),
            _ => None,
        })
        .collect();
    timed.sort();
    let mut out: Vec<(Vec<usize>, Joined)> = Vec::new();
    let mut end = 0u64;
    for (s, e, i) in timed {
        match out.last_mut() {
            Some((members, joined)) if s <= end.saturating_add(gap_ns) => {
                let kind = if s <= end {
                    Joined::Overlapping
                } else {
                    Joined::Consecutive
                };
                *joined = match (*joined, kind) {
                    (Joined::Single, k) => k,
                    (j, k) if j == k => j,
                    _ => Joined::Mixed,
                };
                members.push(i);
                end = end.max(e);
            }
            _ => {
                out.push((vec![i], Joined::Single));
                end = e;
            }
        }
    }
    for (members, _) in &mut out {
        members.sort_unstable();
    }
    for (i, r) in ranges.iter().enumerate() {
        if !matches!(r, (Some(_), Some(_))) {
            out.push((vec![i], Joined::Single));
        }
    }
    out
}

/// Opens each path (a file, a rosbag2 directory, …) and joins those of one recording
/// ([`group_by_time`] with [`SPLIT_GAP_NS`]).
pub fn open_grouped(paths: &[PathBuf]) -> Result<Vec<Grouped>, IngestError> {
    let mut recs: Vec<Option<Recording>> = paths
        .iter()
        .map(|p| open(std::slice::from_ref(p)).map(Some))
        .collect::<Result<_, _>>()?;
    let ranges: Vec<_> = recs
        .iter()
        .map(|r| r.as_ref().map_or((None, None), |r| (r.start_ns, r.end_ns)))
        .collect();
    Ok(group_by_time(&ranges, SPLIT_GAP_NS)
        .into_iter()
        .map(|(members, joined)| {
            let parts: Vec<Recording> = members.iter().filter_map(|&i| recs[i].take()).collect();
            let recording = if parts.len() == 1 {
                parts.into_iter().next().expect("one part")
            } else {
                join(parts)
            };
            let info = GroupInfo {
                paths: members.iter().map(|&i| paths[i].clone()).collect(),
                joined,
                start_ns: recording.start_ns,
                end_ns: recording.end_ns,
            };
            Grouped { recording, info }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn overlapping_and_split_files_are_one_recording_far_ones_are_not() {
        let r = |a: u64, b: u64| (Some(a * S), Some(b * S));
        // Given order: a late session, the robot bag, the ground-truth bag (overlaps the robot
        // bag), the split continuation of the robot bag (3 s gap), an empty file.
        let ranges = [
            r(5000, 5600),
            r(100, 700),
            r(99, 705),
            r(708, 900),
            (None, None),
        ];
        let g = group_by_time(&ranges, SPLIT_GAP_NS);
        assert_eq!(
            g,
            vec![
                (vec![1, 2, 3], Joined::Mixed),
                (vec![0], Joined::Single),
                (vec![4], Joined::Single),
            ]
        );
        let g = group_by_time(&[r(0, 10), r(5, 12)], SPLIT_GAP_NS);
        assert_eq!(g, vec![(vec![0, 1], Joined::Overlapping)]);
        let g = group_by_time(&[r(20, 30), r(0, 16)], SPLIT_GAP_NS);
        assert_eq!(g, vec![(vec![0, 1], Joined::Consecutive)]);
        // 5 s is the limit: 5 s apart joins, 5.000000001 s does not.
        let g = group_by_time(&[r(0, 10), (Some(15 * S), Some(20 * S))], SPLIT_GAP_NS);
        assert_eq!(g.len(), 1);
        let g = group_by_time(&[r(0, 10), (Some(15 * S + 1), Some(20 * S))], SPLIT_GAP_NS);
        assert_eq!(g.len(), 2);
    }
}
