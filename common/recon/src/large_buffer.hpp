#pragma once
// Buffers for fields and spectra (internal to chihat::recon): 64-byte aligned, and for large ones
// 2 MiB aligned with transparent huge pages asked for (madvise). A level of detail writes each
// of its two n³ buffers once, so their page faults are a fixed cost per level, and with 4 KiB
// pages it was the largest one on the VMs measured (docs/reconstruction.md, "Speed": 64 MB of
// fresh pages took 190-240 ms to touch, 4-9 ms as huge pages). Where the kernel has no huge pages
// to give, madvise changes nothing and the buffer is an ordinary one.
//
// Ownership: the caller frees with std::free. Thread safety: like malloc. Cost: O(1) (the pages
// are faulted in when first written).

#include <cstddef>

namespace chihat::detail {

// nullptr when the allocation fails. Suitably aligned for FFTW's SIMD (fftw_alignment_of == 0).
void* allocate_large(std::size_t bytes);

}  // namespace chihat::detail
