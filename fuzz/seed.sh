#!/usr/bin/env bash
# Seeds the corpora from the repository's fixtures and the third-party bags.
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p corpus/mcap corpus/ros1_bag corpus/rosbag2_sqlite corpus/cdr_decode corpus/ros1_decode
find ../fixtures -name '*.mcap' -size -2M -exec cp {} corpus/mcap/ \; 2>/dev/null || true
find ../fixtures -name '*.bag' -size -2M -exec cp {} corpus/ros1_bag/ \; 2>/dev/null || true
find ../fixtures -name '*.db3' -size -2M -exec cp {} corpus/rosbag2_sqlite/ \; 2>/dev/null || true
cp ../../shared/data/*.bag corpus/ros1_bag/ 2>/dev/null || true
