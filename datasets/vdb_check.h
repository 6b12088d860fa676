// A structural check of a .vdb file, run before OpenVDB reads it. OpenVDB's
// reader trusts the file: it allocates from length and count fields and reads
// compressed chunks into fixed buffers without checking them, so a damaged
// file can make it ask for terabytes or write past a buffer. This check walks
// the same records OpenVDB 10's io::Stream reads (file versions 222 to 224),
// with bounded reads only: every length, count and offset is compared with
// the bytes left before anything is read from it.
#pragma once

#include <string>

namespace vplane::datasets {

// Throws InputError(path, "<record>: <problem>") on the first problem, e.g.
// "grid descriptor 1: name length 1500000000 exceeds the 412 bytes left in
// the file (truncated or damaged)". Grids of types other than float, double,
// int32, int64 and vec3 are refused ("grid 'g' holds bool values; vplane
// reads float grids only"), as read_vdb refuses every non-float grid.
void check_vdb_file(const std::string& path);

// A name from a .vdb file as it may appear in a one-line message: printable
// ASCII as is, any other byte as \xNN, at most 60 characters (then "...").
std::string vdb_shown_name(const std::string& name);

}  // namespace vplane::datasets
