#!/usr/bin/env bash
# Seeds the corpora from the repository's fixtures and the third-party bags.
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p corpus/mcap corpus/ros1_bag corpus/rosbag2_sqlite corpus/cdr_decode corpus/ros1_decode corpus/msg_definition
find ../fixtures -name '*.mcap' -size -2M -exec cp {} corpus/mcap/ \; 2>/dev/null || true
find ../fixtures -name '*.bag' -size -2M -exec cp {} corpus/ros1_bag/ \; 2>/dev/null || true
find ../fixtures -name '*.db3' -size -2M -exec cp {} corpus/rosbag2_sqlite/ \; 2>/dev/null || true
# msg_definition: `type\nencoding\n` + definition text, NUL, payload (see common.rs).
printf 'std_msgs/msg/String\nros2msg\nstring data\0\0\1\0\0\3\0\0\0ab\0' > corpus/msg_definition/string
printf 'pkg/msg/Nested\nros2msg\nHeader header\nfloat64[3] v\nInner[] items\n================================================================================\nMSG: pkg/Inner\nuint8 A=1\nstring<=5 name\nint32[<=4] xs\0' > corpus/msg_definition/nested
printf 'pkg/Old\nros1msg\ntime t\nduration d\nchar c\nbyte b\nuint16[] u\0' > corpus/msg_definition/ros1
