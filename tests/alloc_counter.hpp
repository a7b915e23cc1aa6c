// Counting heap allocations in a test binary, with or without AddressSanitizer. Include it from
// exactly one translation unit per test executable (each test_NAME.cpp is one).
//
// Plain build: the binary's own malloc replaces glibc's for every caller (the library, Eigen,
// operator new) and forwards to __libc_malloc. Under ASan that replacement would fight the
// sanitizer's own malloc and crash before main (issue 14, defect 14), so there the count comes from
// the sanitizer's allocation hook instead; the tests run unchanged in both builds.
#pragma once

#include <atomic>
#include <cstddef>

namespace mepnav::test {
inline std::atomic<bool> g_count_allocations{false};
inline std::atomic<long> g_allocations{0};
inline void note_allocation() {
  if (g_count_allocations.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace mepnav::test

#if defined(__SANITIZE_ADDRESS__)
#define MEPNAV_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define MEPNAV_TEST_ASAN 1
#endif
#endif

#ifdef MEPNAV_TEST_ASAN
// From compiler-rt's sanitizer/allocator_interface.h (not shipped with every GCC).
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                         void (*free_hook)(const volatile void*));
namespace mepnav::test {
inline void asan_malloc_hook(const volatile void*, std::size_t) { note_allocation(); }
inline void asan_free_hook(const volatile void*) {}
inline const int kAllocationHookInstalled =
    __sanitizer_install_malloc_and_free_hooks(asan_malloc_hook, asan_free_hook);
}  // namespace mepnav::test
#else
extern "C" void* __libc_malloc(std::size_t size);
extern "C" void* malloc(std::size_t size) {
  mepnav::test::note_allocation();
  return __libc_malloc(size);
}
#endif
