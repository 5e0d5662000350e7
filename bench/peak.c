/* The machine's peak multiply-add rate on one core: 24 independent chains of 8-wide float64 (and
 * 16-wide float32) vector FMAs, as many as the register file holds, timed over a long loop. Both
 * operands stay in registers (the asm statement hides their values from the compiler): with the
 * addend read from memory by every FMA, as here before, the loop was bound by the loads and
 * measured 53 GFLOP/s in float64 where the FMA units give about 87.
 * Build (bench/export.py does this): cc -O2 -march=native -ffp-contract=fast peak.c -o peak
 * Prints one JSON object: GFLOP/s (2 flops per multiply-add), median over rounds. */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CHAINS 24
#define ITERS 2000000L
#define ROUNDS 9

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);      /* CPU time: a shared machine's other jobs do not count */
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

#define PEAK(NAME, T, W)                                                        \
  static double NAME(void) {                                                    \
    typedef T v __attribute__((vector_size(W * sizeof(T))));                    \
    v acc[CHAINS], m, a;                                                        \
    for (int i = 0; i < W; ++i) { m[i] = (T)0.999999; a[i] = (T)1e-7; }         \
    for (int c = 0; c < CHAINS; ++c) acc[c] = m * (T)(c + 1);                   \
    double t0 = now();                                                          \
    for (long k = 0; k < ITERS; ++k) {                                          \
      _Pragma("GCC unroll 24") for (int c = 0; c < CHAINS; ++c) acc[c] = acc[c] * m + a; \
      __asm__ volatile("" : "+v"(m), "+v"(a));                                           \
    }                                                                           \
    double t = now() - t0;                                                      \
    T sink = 0;                                                                 \
    for (int c = 0; c < CHAINS; ++c) sink += acc[c][0];                         \
    if (sink == (T)12345) printf(" ");                                          \
    return 2.0 * CHAINS * W * ITERS / t * 1e-9;                                 \
  }

PEAK(peak_f64, double, 8)
PEAK(peak_f32, float, 16)

int main(void) {
  double g64[ROUNDS], g32[ROUNDS];
  for (int r = 0; r < ROUNDS; ++r) { g64[r] = peak_f64(); g32[r] = peak_f32(); }
  qsort(g64, ROUNDS, sizeof(double), cmp);
  qsort(g32, ROUNDS, sizeof(double), cmp);
  printf("{\"float64_gflops\": {\"median\": %.2f, \"min\": %.2f, \"max\": %.2f}, "
         "\"float32_gflops\": {\"median\": %.2f, \"min\": %.2f, \"max\": %.2f}, \"chains\": %d, \"rounds\": %d}\n",
         g64[ROUNDS / 2], g64[0], g64[ROUNDS - 1], g32[ROUNDS / 2], g32[0], g32[ROUNDS - 1], CHAINS, ROUNDS);
  return 0;
}
