// The memory limit every big allocation is checked against before it is
// made: the machine's physical memory, or less with --max-memory. A request
// above it is refused with an InputError naming the input that asked for it,
// so a bad header or an oversized request never reaches the allocator.
#pragma once

#include <cstddef>
#include <string>

namespace vplane::datasets {

// Bytes; 0 restores the default (physical memory).
void set_memory_limit(std::size_t bytes);
std::size_t memory_limit();
std::size_t physical_memory();

// Throws InputError(where, what + " needs ... , more than ...") if `bytes`
// is above the limit (bytes is a double so that products cannot wrap).
void check_allocation(double bytes, const std::string& where, const std::string& what);

// "512M", "2G", "1.5GiB", "1000000" (bytes) -> bytes; InputError(where, ...)
// for anything else or for 0.
std::size_t parse_bytes(const std::string& text, const std::string& where);

// "1.5 GiB", "12.0 MiB", "512 B".
std::string format_bytes(double bytes);

}  // namespace vplane::datasets
