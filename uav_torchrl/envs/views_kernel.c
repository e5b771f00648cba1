/* The egocentric views of uav_torchrl.envs.views.local_views on the CPU in one pass (float32).

   The tensor path lays every channel of all B scenarios out on grids (tens of MB) and gathers each
   UAV's windows from them; this kernel builds one scenario's planes at a time in scratch memory that
   stays in the cache (the fine other-UAV and not-covered planes, the coarse zone means in the tensor
   path's grid layout), copies each UAV's windows out of them, and writes the scenario's views to the
   outputs with non-temporal stores; the scenarios are shared among threads. Every value is the
   tensor path's, bit for bit: the box sums are differences of integral images of integer-valued
   channels in double (exact), converted to float32 and divided by the same float32 divisors
   (tests/test_views.py checks this on random states). */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

static inline int imin(int a, int b) { return a < b ? a : b; }
static inline int imax(int a, int b) { return a > b ? a : b; }

/* dst[0:len] = src[0:len] (src 16-byte aligned): non-temporal stores where dst is 16-byte aligned too (the
   views are written once and read later, so they need not pass through the cache), else memcpy */
static void stream(float *dst, const float *src, long len) {
#ifdef __SSE2__
    if (((uintptr_t)dst & 15) == 0) {
        long i = 0;
        for (; i + 4 <= len; i += 4) _mm_stream_ps(dst + i, _mm_load_ps(src + i));
        for (; i < len; i++) dst[i] = src[i];
        _mm_sfence();
        return;
    }
#endif
    memcpy(dst, src, sizeof(float) * len);
}

/* each UAV's windows of one scenario: fine rows of s floats from the three planes, coarse rows of sc
   floats from the plan's coarse walls and the four mean planes (inlined with s, sc constant for the
   default sizes, so that every copy has a constant length) */
static inline __attribute__((always_inline)) void windows(
        int s, int sc, int k, int side, int p, int mx, int q_len, int big_h, long cplane, float inv_others,
        const int32_t *cl, const int32_t *zn, const char *crowded, const float *walls, const float *uavs,
        const float *uncovered, const float *coarse_walls, const float *means, float *view, float *coarse) {
    const int h = s / 2;
    for (int u = 0; u < k; u++) {
        const long corner = (long)cl[2 * u + 1] * side + cl[2 * u];
        float *out = view + (long)u * 3 * s * s;
        for (int i = 0; i < s; i++) {
            memcpy(out + i * s, walls + corner + (long)i * side, sizeof(float) * s);
            memcpy(out + (s + i) * s, uavs + corner + (long)i * side, sizeof(float) * s);
            memcpy(out + (2 * s + i) * s, uncovered + corner + (long)i * side, sizeof(float) * s);
        }
        out[s * s + h * s + h] = crowded[u] ? 1.0f : 0.0f;  /* the UAV itself: 1 only where another shares its cell */
        const int zx = zn[2 * u], zy = zn[2 * u + 1];
        const long column = (long)(zx % p) * mx + zx / p;
        float *oc = coarse + (long)u * 5 * sc * sc;
        for (int i = 0; i < sc; i++) {
            const long row = (long)(imin(imax(zy + i * p - big_h + p / 2, -1), q_len) + 1) * p * mx + column;
            memcpy(oc + i * sc, coarse_walls + row, sizeof(float) * sc);
            for (int c = 0; c < 4; c++) memcpy(oc + ((1 + c) * sc + i) * sc, means + c * cplane + row, sizeof(float) * sc);
        }
        const float centre = oc[sc * sc + (sc / 2) * sc + sc / 2] - inv_others;  /* the UAV itself */
        oc[sc * sc + (sc / 2) * sc + sc / 2] = centre < 0.0f ? 0.0f : (centre > 1.0f ? 1.0f : centre);
    }
}

/* what every worker reads: the inputs, the sizes and the tables made once per call */
typedef struct {
    const float *walls, *coarse_walls, *position_m, *covered, *link, *steps;
    const int64_t *plan;
    const int *zone_of, *x0, *x1;
    int k, side, s, sc, g, p, mx, num_uavs;
    float cell_m, zone_m;
    float *view, *coarse;
} shared_t;

typedef struct {
    const shared_t *sh;
    int first, stop, failed;  /* scenarios first ... stop - 1 */
} job_t;

/* the views of scenarios job->first ... job->stop - 1, with the worker's own scratch memory */
static void *scenarios(void *arg) {
    job_t *job = arg;
    const shared_t *sh = job->sh;
    const int k = sh->k, side = sh->side, s = sh->s, sc = sh->sc, g = sh->g, p = sh->p, mx = sh->mx;
    const float cell_m = sh->cell_m, zone_m = sh->zone_m;
    const int *zone_of = sh->zone_of, *x0 = sh->x0, *x1 = sh->x1;
    const int h = s / 2, n = side - 2 * h, m = g * g, q_len = g + p - 1, big_h = (sc / 2) * p, gi = g + 1;
    const int m0 = (big_h - p / 2) / p, w_blocks = (big_h + g - 1 + p / 2) / p - m0 + 1, stored = p * w_blocks;
    const long plane = (long)side * side, cplane = (long)(q_len + 2) * p * mx;
    const long fine_len = (long)k * 3 * s * s, coarse_len = (long)k * 5 * sc * sc;
    const int others = sh->num_uavs - 1 > 1 ? sh->num_uavs - 1 : 1;
    const float inv_others = (float)(1.0 / others);
    float *uavs = calloc(plane, sizeof(float)), *uncovered = calloc(plane, sizeof(float));
    float *means = calloc(4 * cplane, sizeof(float)), *box = malloc(sizeof(float) * stored);
    float *view_block = aligned_alloc(64, ((sizeof(float) * fine_len + 63) / 64) * 64);
    float *coarse_block = aligned_alloc(64, ((sizeof(float) * coarse_len + 63) / 64) * 64);
    double *integral = malloc(sizeof(double) * 4 * gi * gi), *strip = malloc(sizeof(double) * gi);
    int32_t *cl = malloc(sizeof(int32_t) * 2 * k), *zn = malloc(sizeof(int32_t) * 2 * k);
    char *crowded = malloc(k + 1);
    job->failed = !uavs || !uncovered || !means || !box || !view_block || !coarse_block || !integral || !strip
                  || !cl || !zn || !crowded;
    if (job->failed) goto done;
    float divisor[4] = {(float)others, 0.0f, (float)(p * p), (float)(2 * p * p)};
    const float *covered = sh->covered, *link = sh->link, *position_m = sh->position_m, *steps = sh->steps;
    const float *walls = sh->walls, *coarse_walls = sh->coarse_walls;
    const int64_t *plan = sh->plan;
    float *view = sh->view, *coarse = sh->coarse;
    for (int b = job->first; b < job->stop; b++) {
        const float *cov = covered + (long)b * m, *lnk = link + (long)b * m, *pos = position_m + (long)b * k * 2;
        for (int u = 0; u < 2 * k; u++) {  /* fine cell (round half to even, as torch.round) and zone, clamped to
                                              the hall first (the same cells; NaN to 0, never converted) */
            cl[u] = (int)nearbyintf(fminf(fmaxf(pos[u] / cell_m, 0.0f), (float)(n - 1)));
            zn[u] = (int)floorf(fminf(fmaxf(pos[u] / zone_m, 0.0f), (float)(g - 1)));
        }
        /* fine planes: zones not covered (the fine rows of one zone row are equal); other UAVs, and which
           UAVs share their cell with another (counts first, then the 0 / 1 channel) */
        for (int fy = 0; fy < n; fy++) {
            float *out = uncovered + (long)(h + fy) * side + h;
            if (fy > 0 && zone_of[fy] == zone_of[fy - 1]) {
                memcpy(out, out - side, sizeof(float) * n);
                continue;
            }
            const float *row = cov + zone_of[fy] * g;
            for (int fx = 0; fx < n; fx++) out[fx] = row[zone_of[fx]] == 0.0f ? 1.0f : 0.0f;
        }
        for (int u = 0; u < k; u++) uavs[(long)(h + cl[2 * u + 1]) * side + h + cl[2 * u]] += 1.0f;
        for (int u = 0; u < k; u++) crowded[u] = uavs[(long)(h + cl[2 * u + 1]) * side + h + cl[2 * u]] > 1.0f;
        for (int u = 0; u < k; u++) uavs[(long)(h + cl[2 * u + 1]) * side + h + cl[2 * u]] = 1.0f;
        /* coarse means: the integral image of each channel (UAV count, F_m, not covered, 2 x link), then for
           each grid row q + 1 (zone rows q - p + 1 ... q) the box sums of the stored columns, divided */
        memset(integral, 0, sizeof(double) * 4 * gi * gi);
        for (int u = 0; u < k; u++) integral[(zn[2 * u + 1] + 1) * gi + zn[2 * u] + 1] += 1.0;
        for (int y = 0; y < g; y++)
            for (int x = 0; x < g; x++) {
                const float value = cov[y * g + x];
                integral[1 * gi * gi + (y + 1) * gi + x + 1] = value;
                integral[2 * gi * gi + (y + 1) * gi + x + 1] = value == 0.0f ? 1.0 : 0.0;
                integral[3 * gi * gi + (y + 1) * gi + x + 1] = (double)(2.0f * lnk[y * g + x]);
            }
        for (int c = 0; c < 4; c++) {
            double *I = integral + (long)c * gi * gi;
            for (int y = 1; y <= g; y++)
                for (int x = 0; x <= g; x++) I[y * gi + x] += I[(y - 1) * gi + x];
            for (int x = 1; x <= g; x++)  /* the rows as independent lanes */
                for (int y = 1; y <= g; y++) I[y * gi + x] += I[y * gi + x - 1];
        }
        divisor[1] = (float)(p * p) * (steps[b] > 1.0f ? steps[b] : 1.0f);
        for (int c = 0; c < 4; c++) {
            const double *I = integral + (long)c * gi * gi;
            for (int q = 0; q < q_len; q++) {
                const double *top = I + (long)(imin(q, g - 1) + 1) * gi, *bottom = I + (long)imax(q - p + 1, 0) * gi;
                for (int x = 0; x <= g; x++) strip[x] = top[x] - bottom[x];
                for (int i = 0; i < stored; i++) box[i] = (float)(strip[x1[i]] - strip[x0[i]]);
                for (int i = 0; i < stored; i++) box[i] = box[i] / divisor[c];
                float *dst = means + c * cplane + (long)(q + 1) * p * mx + m0;
                for (int ph = 0; ph < p; ph++) memcpy(dst + ph * mx, box + ph * w_blocks, sizeof(float) * w_blocks);
            }
        }
        const float *wp = walls + plan[b] * plane, *cw = coarse_walls + plan[b] * cplane;
        if (s == 15 && sc == 9)  /* the default sizes */
            windows(15, 9, k, side, p, mx, q_len, big_h, cplane, inv_others, cl, zn, crowded, wp, uavs, uncovered, cw,
                    means, view_block, coarse_block);
        else
            windows(s, sc, k, side, p, mx, q_len, big_h, cplane, inv_others, cl, zn, crowded, wp, uavs, uncovered, cw,
                    means, view_block, coarse_block);
        stream(view + b * fine_len, view_block, fine_len);
        stream(coarse + b * coarse_len, coarse_block, coarse_len);
        for (int u = 0; u < k; u++) uavs[(long)(h + cl[2 * u + 1]) * side + h + cl[2 * u]] = 0.0f;
    }
done:
    free(uavs); free(uncovered); free(means); free(box); free(view_block); free(coarse_block);
    free(integral); free(strip); free(cl); free(zn); free(crowded);
    return NULL;
}

/* walls [P, side, side] float (padded rasters, 0 / 1); coarse_walls [P, G + p + 1, p, mx] float; position_m
   [N, K, 2] float; plan [N] int64 (each < P); covered (F_m), link [N, G G] float; steps [N] float; writes
   view [N, K, 3, S, S] and coarse [N, K, 5, Sc, Sc] float. r: fine cells per zone; the scenarios are
   shared among `threads` threads. Returns 0, or 1 when out of memory. */
int local_views(const float *walls, const float *coarse_walls, const float *position_m, const int64_t *plan,
                const float *covered, const float *link, const float *steps, int nb, int k, int side,
                int s, int sc, int g, int p, int r, int mx, int num_uavs, int threads, float cell_m, float zone_m,
                float *view, float *coarse) {
    const int h = s / 2, n = side - 2 * h, big_h = (sc / 2) * p;
    const int m0 = (big_h - p / 2) / p, w_blocks = (big_h + g - 1 + p / 2) / p - m0 + 1, stored = p * w_blocks;
    threads = imax(1, imin(threads, nb));
    int *zone_of = malloc(sizeof(int) * n), *x0 = malloc(sizeof(int) * stored), *x1 = malloc(sizeof(int) * stored);
    job_t *jobs = malloc(sizeof(job_t) * threads);
    pthread_t *ids = malloc(sizeof(pthread_t) * threads);
    char *started = calloc(threads, 1);
    int failed = !zone_of || !x0 || !x1 || !jobs || !ids || !started;
    if (!failed) {
        for (int f = 0; f < n; f++) zone_of[f] = imin(f / r, g - 1);  /* fine cell f lies in zone min(f // r, G - 1) */
        for (int ph = 0; ph < p; ph++)  /* stored column (ph, m0 + w): centre zone column u, zone columns x0 ... x1 - 1 */
            for (int w = 0; w < w_blocks; w++) {
                const int u = (m0 + w) * p + ph - big_h, i = ph * w_blocks + w;
                x0[i] = imin(imax(u - p / 2, 0), g);
                x1[i] = imax(imin(u + p / 2 + 1, g), x0[i]);
            }
        const shared_t sh = {walls, coarse_walls, position_m, covered, link, steps, plan, zone_of, x0, x1,
                             k, side, s, sc, g, p, mx, num_uavs, cell_m, zone_m, view, coarse};
        for (int t = 0; t < threads; t++) {
            jobs[t] = (job_t){&sh, (int)((long)nb * t / threads), (int)((long)nb * (t + 1) / threads), 0};
            if (t > 0) started[t] = pthread_create(&ids[t], NULL, scenarios, &jobs[t]) == 0;
        }
        scenarios(&jobs[0]);
        for (int t = 1; t < threads; t++) {
            if (started[t]) pthread_join(ids[t], NULL);
            else scenarios(&jobs[t]);  /* no thread: this one does it */
            failed |= jobs[t].failed;
        }
        failed |= jobs[0].failed;
    }
    free(zone_of); free(x0); free(x1); free(jobs); free(ids); free(started);
    return failed;
}
