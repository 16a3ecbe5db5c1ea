/* Multiple scattering of the sky (module _sky_ms), C99 on the CPython + NumPy C APIs.
 *
 *   transport   kernels/sky/ms_transport.py transport_numpy, operation for operation: the
 *               march of rays (r, mu) for each of their (mu_s, phi) combos, with the source
 *               "sun" (single scattering + ground), "table" (the accurate tables' C_s and
 *               ground irradiance), "psi" (Hillaire 2020's multiple-scattering LUT) or
 *               "unit" (a unit isotropic field, Hillaire 2020 eq. 8).
 *
 * Formulas and their sources are in the docstrings of kernels/sky/ms_transport.py and
 * kernels/sky/ms_grid.py.  The function writes into a caller-allocated output, handles
 * the rays begin, begin + stride, ... and releases the GIL while it computes, so Python
 * runs it on 2 threads (kernels/sky/ms_native.py).  The caller validates the physical
 * ranges; this file checks every argument with checks.h (dtype, layout, finite values,
 * shapes, begin/stride) and clamps both ends of every table index (table_index).  One
 * exception: the caller may declare the "table" source's tables already found finite
 * (tables_finite = 1; kernels/sky/ms_accurate.py checks a table once, when it is made or
 * read, and keeps it read-only), because that check of tens of MB would otherwise be
 * repeated by every thread of every gather and cost more than the gather's march.  The
 * tables' values never index memory, so skipping it can only give a non-finite radiance,
 * never an out-of-bounds read.
 *
 * Why one file: one C file is one extension module (setup.py builds each src/<name>.c into
 * _<name>); the four sources share the march and are selected per call, so they stay
 * static helpers of the one entry point, inlined into its loop.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <numpy/arrayobject.h>

#include <stdlib.h>
#include <string.h>

#include "checks.h"
#include "sky_shared.h"

enum { MODE_SUN = 0, MODE_TABLE = 1, MODE_PSI = 2, MODE_UNIT = 3 };

#define FUNCTION "_sky_ms.transport"

static int check_array(PyArrayObject *array, int type, int ndim, const char *name)
{
    return check_input(array, type, ndim, FUNCTION, name) && check_finite(array, FUNCTION, name);
}

/* (index0, weight) of x in [0, 1] on n uniform nodes, both ends clamped. */
static int locate_uniform(double x, int n, double *weight)
{
    double f = clamp(x, 0.0, 1.0) * (n - 1);
    int i = table_index(f, n - 2);
    *weight = clamp(f - i, 0.0, 1.0);
    return i;
}

/* (index0, weight) of x on n increasing nodes, both ends clamped (np.searchsorted 'right' - 1). */
static int locate_nodes(double x, const double *nodes, int n, double *weight)
{
    int lo = 0, hi = n; /* first index with nodes[index] > x */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (nodes[mid] > x) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    int i = table_index((double)(lo - 1), n - 2);
    *weight = clamp((x - nodes[i]) / (nodes[i + 1] - nodes[i]), 0.0, 1.0);
    return i;
}

static double cos_azimuth(double mu, double mu_s, double nu)
{
    double a = 1.0 - mu * mu, b = 1.0 - mu_s * mu_s;
    double denominator = sqrt((a > 0.0 ? a : 0.0) * (b > 0.0 ? b : 0.0));
    if (!(denominator > 1e-12)) {
        return 1.0;
    }
    return clamp((nu - mu * mu_s) / denominator, -1.0, 1.0);
}

typedef struct {
    int mode, W, S, F, Sc;
    double planet, top;
    Atmosphere atmosphere;
    const double *extinction, *scattering, *solar, *albedo;
    const int *species;
    ColumnLUT lut;
    const int *kinds, *lengths;
    const double *g, *phase_tables;
    int phase_stride;
    const double *tables; /* (Sc, n_r, n_v, n_a, n_s, W), normalised */
    const double *log_scale; /* (n_r, n_s): log of the tables' scale (ms_accurate.scale_of) */
    int n_r, n_s, n_v, n_a;
    const double *sun_nodes; /* (n_s) increasing offsets u = theta_s - theta_h(r), radians */
    const double *view_nodes; /* (n_v) increasing view zenith angles, radians (crowded at the horizon) */
    const double *psi; /* (n_h, n_m, W) */
    int n_h, n_m;
    const double *ground_nodes, *ground; /* (n_g), (n_g, W) log of the ground irradiance */
    int n_g;
    int use_slice; /* MODE_TABLE: interpolate each step's (altitude, view zenith) slice once (see march_ray) */
} Context;

/* The (altitude, view zenith) part of the table lookup at a march sample: the same for all
 * of the sample's combos (ms_grid.locate). */
typedef struct {
    int ir, kv;
    double wr, wv, horizon;
} SampleNodes;

static void sample_nodes(const Context *c, double r, double mu, SampleNodes *n)
{
    double thickness = c->top - c->planet;
    double altitude = clamp(r - c->planet, 0.0, thickness);
    n->ir = locate_uniform(sqrt(altitude / thickness), c->n_r, &n->wr);
    n->horizon = 0.5 * PI + acos(clamp(c->planet / (r > c->planet ? r : c->planet), -1.0, 1.0));
    n->kv = locate_nodes(acos(clamp(mu, -1.0, 1.0)), c->view_nodes, c->n_v, &n->wv);
}

/* slice (Sc, n_a, n_s, W) = the bilinear (altitude, view zenith) interpolation of the tables at
 * one sample: each (species, altitude, view zenith) block (n_a, n_s, W) is contiguous. */
static void table_slice(const Context *c, const SampleNodes *n, const double *rho, double *slice)
{
    size_t block = (size_t)c->n_a * c->n_s * c->W, stride_v = block, stride_r = stride_v * c->n_v;
    size_t stride_species = stride_r * c->n_r;
    double w[4] = {(1.0 - n->wr) * (1.0 - n->wv), (1.0 - n->wr) * n->wv, n->wr * (1.0 - n->wv), n->wr * n->wv};
    for (int s = 0; s < c->Sc; s++) {
        if (!(rho[c->species[s]] > 0.0)) {
            continue;
        }
        const double *base = c->tables + (size_t)s * stride_species + (size_t)n->ir * stride_r + (size_t)n->kv * stride_v;
        const double *b00 = base, *b01 = base + stride_v, *b10 = base + stride_r, *b11 = b10 + stride_v;
        double *target = slice + (size_t)s * block;
        for (size_t k = 0; k < block; k++) {
            target[k] = (w[0] * b00[k] + w[1] * b01[k]) + (w[2] * b10[k] + w[3] * b11[k]);
        }
    }
}

/* G = (albedo/pi) E(mu_s) at the ground, log-linear in sun zenith (ms_transport.ground_lookup). */
static void ground_radiance(const Context *c, double mu_s, double *out)
{
    double w;
    int i = locate_nodes(acos(clamp(mu_s, -1.0, 1.0)), c->ground_nodes, c->n_g, &w);
    const double *a = c->ground + (size_t)i * c->W, *b = a + c->W;
    for (int k = 0; k < c->W; k++) {
        out[k] = c->albedo[k] / PI * exp((1.0 - w) * a[k] + w * b[k]);
    }
}

/* Add weight[w] * J(sample)[w] to acc for one combo; rho (K) at the sample, scratch (2W). */
static void add_source(const Context *c, double r, double mu, double mu_s, double nu, const double *rho,
                       const double *phase, const double *weight, double *acc, double *scratch,
                       const SampleNodes *nodes, const double *slice)
{
    int W = c->W;
    if (c->mode == MODE_UNIT) {
        for (int s = 0; s < c->Sc; s++) {
            double density = rho[c->species[s]];
            const double *beta = c->scattering + (size_t)s * W;
            for (int k = 0; k < W; k++) {
                acc[k] += weight[k] * density * beta[k];
            }
        }
        return;
    }
    if (c->mode == MODE_SUN) {
        double columns[MAX_SPECIES];
        if (lut_lookup(&c->lut, r, mu_s, columns)) {
            return; /* the planet's shadow */
        }
        double *sun_t = scratch;
        for (int k = 0; k < W; k++) {
            double depth = 0.0;
            for (int q = 0; q < c->atmosphere.species; q++) {
                depth += columns[q] * c->extinction[q * W + k];
            }
            sun_t[k] = weight[k] * exp(-depth) * c->solar[k];
        }
        for (int s = 0; s < c->Sc; s++) {
            double factor = rho[c->species[s]] * phase[s];
            const double *beta = c->scattering + (size_t)s * W;
            for (int k = 0; k < W; k++) {
                acc[k] += sun_t[k] * (factor * beta[k]);
            }
        }
        return;
    }
    if (c->mode == MODE_PSI) {
        double wh, wm;
        double thickness = c->top - c->planet;
        int ih = locate_uniform((r - c->planet) / thickness, c->n_h, &wh);
        int im = locate_uniform(0.5 * (mu_s + 1.0), c->n_m, &wm);
        const double *p00 = c->psi + ((size_t)ih * c->n_m + im) * W, *p01 = p00 + W;
        const double *p10 = p00 + (size_t)c->n_m * W, *p11 = p10 + W;
        double *sigma = scratch;
        for (int k = 0; k < W; k++) {
            sigma[k] = 0.0;
        }
        for (int s = 0; s < c->Sc; s++) {
            double density = rho[c->species[s]];
            const double *beta = c->scattering + (size_t)s * W;
            for (int k = 0; k < W; k++) {
                sigma[k] += density * beta[k];
            }
        }
        for (int k = 0; k < W; k++) {
            double value = (1 - wh) * ((1 - wm) * p00[k] + wm * p01[k]) + wh * ((1 - wm) * p10[k] + wm * p11[k]);
            acc[k] += weight[k] * (sigma[k] * value);
        }
        return;
    }
    /* MODE_TABLE: 4D multilinear lookup of C_s, ms_grid.locate / interpolate */
    double wr = nodes->wr, ws, wv = nodes->wv, wa;
    int ir = nodes->ir, kv = nodes->kv;
    int js = locate_nodes(acos(clamp(mu_s, -1.0, 1.0)) - nodes->horizon, c->sun_nodes, c->n_s, &ws);
    int la = locate_uniform(acos(cos_azimuth(mu, mu_s, nu)) / PI, c->n_a, &wa);
    const double *ls = c->log_scale + (size_t)ir * c->n_s + js;
    double scale = exp((1 - wr) * ((1 - ws) * ls[0] + ws * ls[1]) + wr * ((1 - ws) * ls[c->n_s] + ws * ls[c->n_s + 1]));
    if (slice != NULL) {
        /* the remaining bilinear (azimuth, sun offset) lookup in the sample's slice */
        size_t block = (size_t)c->n_a * c->n_s * W;
        const double *p00 = slice + ((size_t)la * c->n_s + js) * W, *p01 = p00 + W;
        const double *p10 = p00 + (size_t)c->n_s * W, *p11 = p10 + W;
        double w00 = (1.0 - ws) * (1.0 - wa), w01 = ws * (1.0 - wa), w10 = (1.0 - ws) * wa, w11 = ws * wa;
        for (int s = 0; s < c->Sc; s++) {
            double density = rho[c->species[s]];
            if (!(density > 0.0)) {
                continue;
            }
            const double *beta = c->scattering + (size_t)s * W;
            size_t o = (size_t)s * block;
            for (int k = 0; k < W; k++) {
                double value = (w00 * p00[o + k] + w01 * p01[o + k]) + (w10 * p10[o + k] + w11 * p11[o + k]);
                acc[k] += weight[k] * (density * beta[k]) * value * scale;
            }
        }
        return;
    }
    size_t stride_s = (size_t)W, stride_a = stride_s * c->n_s, stride_v = stride_a * c->n_a;
    size_t stride_r = stride_v * c->n_v, stride_species = stride_r * c->n_r;
    double corner_w[16];
    size_t corner_offset[16];
    int count = 0;
    for (int dr = 0; dr < 2; dr++) {
        double a = dr ? wr : 1.0 - wr;
        for (int ds = 0; ds < 2; ds++) {
            double b = a * (ds ? ws : 1.0 - ws);
            for (int dv = 0; dv < 2; dv++) {
                double e = b * (dv ? wv : 1.0 - wv);
                for (int da = 0; da < 2; da++) {
                    double f = e * (da ? wa : 1.0 - wa);
                    corner_w[count] = f;
                    corner_offset[count] = (size_t)(ir + dr) * stride_r + (size_t)(js + ds) * stride_s
                                           + (size_t)(kv + dv) * stride_v + (size_t)(la + da) * stride_a;
                    count++;
                }
            }
        }
    }
    double *value = scratch;
    for (int s = 0; s < c->Sc; s++) {
        double density = rho[c->species[s]];
        if (!(density > 0.0)) {
            continue;
        }
        const double *base = c->tables + (size_t)s * stride_species;
        for (int k = 0; k < W; k++) {
            value[k] = 0.0;
        }
        for (int q = 0; q < 16; q++) {
            if (corner_w[q] == 0.0) {
                continue;
            }
            const double *cell = base + corner_offset[q];
            double f = corner_w[q];
            for (int k = 0; k < W; k++) {
                value[k] += f * cell[k];
            }
        }
        const double *beta = c->scattering + (size_t)s * W;
        for (int k = 0; k < W; k++) {
            acc[k] += weight[k] * (density * beta[k]) * value[k] * scale;
        }
    }
}

/* One ray: out (S, F, W) for its combos. work: 4W + 3W scratch, plus S*F nu values, S*F*Sc phases. */
static void march_ray(const Context *c, double r0, double mu0, int hits, const double *mu_s0, const double *cos_phi0,
                      int steps, double *out, double *work, double *nu, double *phase, double *slice)
{
    int W = c->W, S = c->S, F = c->F;
    double planet = c->planet, top = c->top;
    double *transmittance = work, *sigma_t = work + W, *tau = work + 2 * W, *weight = work + 3 * W;
    double *scratch = work + 4 * W;
    double rho[MAX_SPECIES];
    double sin_mu = sqrt(1.0 - mu0 * mu0 > 0.0 ? 1.0 - mu0 * mu0 : 0.0);
    for (int s = 0; s < S; s++) {
        double sin_s = sqrt(1.0 - mu_s0[s] * mu_s0[s] > 0.0 ? 1.0 - mu_s0[s] * mu_s0[s] : 0.0);
        for (int f = 0; f < F; f++) {
            double value = clamp(mu0 * mu_s0[s] + sin_mu * sin_s * cos_phi0[f], -1.0, 1.0);
            nu[s * F + f] = value;
            if (c->mode == MODE_SUN) {
                for (int q = 0; q < c->Sc; q++) {
                    phase[((size_t)s * F + f) * c->Sc + q] = phase_value(
                        c->kinds[q], c->g[q], c->phase_tables + (size_t)q * c->phase_stride, c->lengths[q], value);
                }
            }
        }
    }
    /* geometry.ray_segment_in_atmosphere */
    double discriminant_top = r0 * r0 * (mu0 * mu0 - 1.0) + top * top;
    double t_exit = far_distance(r0, mu0, top);
    int inside = r0 <= top;
    double t_start = inside ? 0.0 : near_distance(r0, mu0, top);
    double t_ground = near_distance(r0, mu0, planet);
    double t_end = hits ? (t_ground > t_start ? t_ground : t_start) : t_exit;
    int misses = (r0 > top) && (discriminant_top < 0.0 || mu0 >= 0.0);
    t_end = misses ? t_start : (t_end > t_start ? t_end : t_start);
    double split = clamp(-r0 * mu0, t_start, t_end);
    double down = split - t_start, up = t_end - split;
    for (int k = 0; k < W; k++) {
        transmittance[k] = 1.0;
    }
    for (int i = 0; i < 2 * steps; i++) {
        double ta, tb, t;
        if (i < steps) {
            double ua = (double)i / steps, ub = (double)(i + 1) / steps, um = (i + 0.5) / steps;
            ta = split - down * (1.0 - ua) * (1.0 - ua);
            tb = split - down * (1.0 - ub) * (1.0 - ub);
            t = split - down * (1.0 - um) * (1.0 - um);
        } else {
            int j = i - steps;
            double ua = (double)j / steps, ub = (double)(j + 1) / steps, um = (j + 0.5) / steps;
            ta = split + up * ua * ua;
            tb = split + up * ub * ub;
            t = split + up * um * um;
        }
        double dt = tb - ta;
        if (!(dt > 0.0)) {
            continue;
        }
        double rr = r0 * r0 + 2.0 * r0 * mu0 * t + t * t;
        double r = sqrt(rr > planet * planet ? rr : planet * planet);
        densities(&c->atmosphere, r - planet, rho);
        for (int k = 0; k < W; k++) {
            double sum = 0.0;
            for (int q = 0; q < c->atmosphere.species; q++) {
                sum += rho[q] * c->extinction[q * W + k];
            }
            sigma_t[k] = sum;
            tau[k] = sum * dt;
            /* (1 - exp(-sigma dt)) / sigma, -> dt as sigma -> 0 (Hillaire 2015 eq. 5-6) */
            double segment = sum > 0.0 ? -expm1(-tau[k]) / sum : dt;
            weight[k] = transmittance[k] * segment;
        }
        double mu = clamp((r0 * mu0 + t) / r, -1.0, 1.0);
        SampleNodes nodes = {0, 0, 0.0, 0.0, 0.0};
        if (c->mode == MODE_TABLE) {
            sample_nodes(c, r, mu, &nodes);
            if (c->use_slice) {
                table_slice(c, &nodes, rho, slice);
            }
        }
        for (int s = 0; s < S; s++) {
            for (int f = 0; f < F; f++) {
                double value = nu[s * F + f];
                double mu_s = clamp((r0 * mu_s0[s] + t * value) / r, -1.0, 1.0);
                add_source(c, r, mu, mu_s, value, rho, phase + ((size_t)s * F + f) * c->Sc, weight,
                           out + ((size_t)s * F + f) * W, scratch, &nodes, c->use_slice ? slice : NULL);
            }
        }
        for (int k = 0; k < W; k++) {
            transmittance[k] = transmittance[k] * exp(-tau[k]);
        }
    }
    if (c->mode == MODE_UNIT || !hits) {
        return;
    }
    double discriminant = r0 * r0 * (mu0 * mu0 - 1.0) + planet * planet;
    if (!(r0 <= top || (discriminant >= 0.0 && mu0 < 0.0))) {
        return;
    }
    double *ground = scratch;
    for (int s = 0; s < S; s++) {
        for (int f = 0; f < F; f++) {
            double mu_g = clamp((r0 * mu_s0[s] + t_end * nu[s * F + f]) / planet, -1.0, 1.0);
            double *target = out + ((size_t)s * F + f) * W;
            if (c->mode == MODE_SUN) {
                double columns[MAX_SPECIES];
                if (lut_lookup(&c->lut, planet, mu_g, columns)) {
                    continue;
                }
                double cosine = mu_g > 0.0 ? mu_g : 0.0;
                for (int k = 0; k < W; k++) {
                    double depth = 0.0;
                    for (int q = 0; q < c->atmosphere.species; q++) {
                        depth += columns[q] * c->extinction[q * W + k];
                    }
                    double sun_t = exp(-depth) * c->solar[k];
                    target[k] += transmittance[k] * ((c->albedo[k] / PI) * sun_t * cosine);
                }
            } else {
                ground_radiance(c, mu_g, ground);
                for (int k = 0; k < W; k++) {
                    target[k] += transmittance[k] * ground[k];
                }
            }
        }
    }
}

static PyObject *ms_transport(PyObject *self, PyObject *args)
{
    PyArrayObject *out_a, *ray_r_a, *ray_mu_a, *hits_a, *mu_s_a, *cos_phi_a, *layers_a, *counts_a, *ext_a, *sca_a,
        *species_a, *solar_a, *albedo_a, *lut_a, *kinds_a, *g_a, *ptables_a, *plengths_a, *tables_a, *log_scale_a,
        *sun_nodes_a, *view_nodes_a,
        *psi_a, *ground_nodes_a, *ground_a;
    double planet, top;
    int steps, mode, tables_finite, begin, stride;
    if (!PyArg_ParseTuple(args, "O!O!O!O!O!O!ddiiO!O!O!O!O!O!O!O!O!O!O!O!O!O!O!O!O!O!O!iii", &PyArray_Type, &out_a,
                          &PyArray_Type, &ray_r_a, &PyArray_Type, &ray_mu_a, &PyArray_Type, &hits_a, &PyArray_Type,
                          &mu_s_a, &PyArray_Type, &cos_phi_a, &planet, &top, &steps, &mode, &PyArray_Type, &layers_a,
                          &PyArray_Type, &counts_a, &PyArray_Type, &ext_a, &PyArray_Type, &sca_a, &PyArray_Type,
                          &species_a, &PyArray_Type, &solar_a, &PyArray_Type, &albedo_a, &PyArray_Type, &lut_a,
                          &PyArray_Type, &kinds_a, &PyArray_Type, &g_a, &PyArray_Type, &ptables_a, &PyArray_Type,
                          &plengths_a, &PyArray_Type, &tables_a, &PyArray_Type, &log_scale_a, &PyArray_Type,
                          &sun_nodes_a, &PyArray_Type, &view_nodes_a, &PyArray_Type, &psi_a,
                          &PyArray_Type, &ground_nodes_a, &PyArray_Type, &ground_a, &tables_finite, &begin,
                          &stride)) {
        return NULL;
    }
    Context c;
    memset(&c, 0, sizeof(c));
    if (!check_output(out_a, NPY_FLOAT64, 4, FUNCTION, "out") || !check_split(begin, stride, FUNCTION)
        || !unpack_atmosphere(layers_a, counts_a, planet, top, &c.atmosphere, FUNCTION) || !check_array(ray_r_a, NPY_FLOAT64, 1, "ray_r")
        || !check_array(ray_mu_a, NPY_FLOAT64, 1, "ray_mu") || !check_input(hits_a, NPY_UINT8, 1, FUNCTION, "ray_hits_ground")
        || !check_array(mu_s_a, NPY_FLOAT64, 2, "mu_s") || !check_array(cos_phi_a, NPY_FLOAT64, 2, "cos_phi")
        || !check_array(ext_a, NPY_FLOAT64, 2, "extinction") || !check_array(sca_a, NPY_FLOAT64, 2, "scattering")
        || !check_input(species_a, NPY_INT32, 1, FUNCTION, "scattering_species")
        || !check_array(solar_a, NPY_FLOAT64, 1, "solar") || !check_array(albedo_a, NPY_FLOAT64, 1, "albedo")
        || !check_array(lut_a, NPY_FLOAT64, 3, "lut") || !check_input(kinds_a, NPY_INT32, 1, FUNCTION, "phase_kinds")
        || !check_array(g_a, NPY_FLOAT64, 1, "phase_g") || !check_array(ptables_a, NPY_FLOAT64, 2, "phase_tables")
        || !check_input(plengths_a, NPY_INT32, 1, FUNCTION, "phase_lengths")
        || !check_input(tables_a, NPY_FLOAT64, 6, FUNCTION, "tables")
        || (!tables_finite && !check_finite(tables_a, FUNCTION, "tables")) || !check_array(log_scale_a, NPY_FLOAT64, 2, "log_scale") || !check_array(sun_nodes_a, NPY_FLOAT64, 1, "sun_nodes")
        || !check_array(view_nodes_a, NPY_FLOAT64, 1, "view_nodes")
        || !check_array(psi_a, NPY_FLOAT64, 3, "psi") || !check_array(ground_nodes_a, NPY_FLOAT64, 1, "ground_nodes")
        || !check_array(ground_a, NPY_FLOAT64, 2, "ground_irradiance")) {
        return NULL;
    }
    int N = (int)PyArray_DIM(out_a, 0);
    c.mode = mode;
    c.S = (int)PyArray_DIM(out_a, 1);
    c.F = (int)PyArray_DIM(out_a, 2);
    c.W = (int)PyArray_DIM(out_a, 3);
    c.Sc = (int)PyArray_DIM(species_a, 0);
    c.planet = planet;
    c.top = top;
    int K = c.atmosphere.species;
    int bad = mode < MODE_SUN || mode > MODE_UNIT || N < 0 || c.S < 1 || c.F < 1 || c.W < 1 || steps < 1
              || c.Sc > MAX_SPECIES || PyArray_DIM(ray_r_a, 0) != N
              || PyArray_DIM(ray_mu_a, 0) != N || PyArray_DIM(hits_a, 0) != N || PyArray_DIM(mu_s_a, 0) != N || PyArray_DIM(mu_s_a, 1) != c.S
              || PyArray_DIM(cos_phi_a, 0) != N || PyArray_DIM(cos_phi_a, 1) != c.F
              || PyArray_DIM(ext_a, 0) != K || PyArray_DIM(ext_a, 1) != c.W || PyArray_DIM(sca_a, 0) != c.Sc
              || (c.Sc > 0 && PyArray_DIM(sca_a, 1) != c.W) || PyArray_DIM(solar_a, 0) != c.W
              || PyArray_DIM(albedo_a, 0) != c.W;
    if (!bad) {
        const int *species = (const int *)PyArray_DATA(species_a);
        for (int s = 0; s < c.Sc; s++) {
            bad |= species[s] < 0 || species[s] >= K;
        }
    }
    if (!bad && mode == MODE_SUN) {
        bad = PyArray_DIM(lut_a, 0) < 2 || PyArray_DIM(lut_a, 1) < 2 || PyArray_DIM(lut_a, 2) != K
              || PyArray_DIM(kinds_a, 0) != c.Sc || PyArray_DIM(g_a, 0) != c.Sc || PyArray_DIM(plengths_a, 0) != c.Sc
              || (c.Sc > 0 && PyArray_DIM(ptables_a, 0) < c.Sc);
        const int *lengths = (const int *)PyArray_DATA(plengths_a), *kinds = (const int *)PyArray_DATA(kinds_a);
        for (int s = 0; !bad && s < c.Sc; s++) {
            bad |= lengths[s] > PyArray_DIM(ptables_a, 1) || (kinds[s] == 3 && lengths[s] < 2);
        }
    }
    if (!bad && mode == MODE_TABLE) {
        bad = PyArray_DIM(tables_a, 0) != c.Sc || PyArray_DIM(tables_a, 5) != c.W || PyArray_DIM(tables_a, 1) < 2
              || PyArray_DIM(tables_a, 2) < 2 || PyArray_DIM(tables_a, 3) < 2 || PyArray_DIM(tables_a, 4) < 2
              || PyArray_DIM(sun_nodes_a, 0) != PyArray_DIM(tables_a, 4)
              || PyArray_DIM(view_nodes_a, 0) != PyArray_DIM(tables_a, 2)
              || PyArray_DIM(log_scale_a, 0) != PyArray_DIM(tables_a, 1) || PyArray_DIM(log_scale_a, 1) != PyArray_DIM(tables_a, 4);
    }
    if (!bad && mode == MODE_PSI) {
        bad = PyArray_DIM(psi_a, 0) < 2 || PyArray_DIM(psi_a, 1) < 2 || PyArray_DIM(psi_a, 2) != c.W;
    }
    if (!bad && (mode == MODE_TABLE || mode == MODE_PSI)) {
        bad = PyArray_DIM(ground_nodes_a, 0) < 2 || PyArray_DIM(ground_a, 0) != PyArray_DIM(ground_nodes_a, 0)
              || PyArray_DIM(ground_a, 1) != c.W;
    }
    if (!bad && mode == MODE_TABLE) {
        const double *nodes = (const double *)PyArray_DATA(sun_nodes_a);
        for (npy_intp i = 1; i < PyArray_DIM(sun_nodes_a, 0); i++) {
            bad |= !(nodes[i] > nodes[i - 1]);
        }
        const double *views = (const double *)PyArray_DATA(view_nodes_a);
        for (npy_intp i = 1; i < PyArray_DIM(view_nodes_a, 0); i++) {
            bad |= !(views[i] > views[i - 1]);
        }
    }
    if (!bad && (mode == MODE_TABLE || mode == MODE_PSI)) {
        const double *nodes = (const double *)PyArray_DATA(ground_nodes_a);
        for (npy_intp i = 1; i < PyArray_DIM(ground_nodes_a, 0); i++) {
            bad |= !(nodes[i] > nodes[i - 1]);
        }
    }
    if (bad) {
        fail("%s: inconsistent array shapes, modes or node orders", FUNCTION);
        return NULL;
    }
    c.extinction = (const double *)PyArray_DATA(ext_a);
    c.scattering = (const double *)PyArray_DATA(sca_a);
    c.solar = (const double *)PyArray_DATA(solar_a);
    c.albedo = (const double *)PyArray_DATA(albedo_a);
    c.species = (const int *)PyArray_DATA(species_a);
    c.lut.table = (const double *)PyArray_DATA(lut_a);
    c.lut.n_r = (int)PyArray_DIM(lut_a, 0);
    c.lut.n_mu = (int)PyArray_DIM(lut_a, 1);
    c.lut.species = K;
    c.lut.planet_radius = planet;
    c.lut.top_radius = top;
    c.kinds = (const int *)PyArray_DATA(kinds_a);
    c.lengths = (const int *)PyArray_DATA(plengths_a);
    c.g = (const double *)PyArray_DATA(g_a);
    c.phase_tables = (const double *)PyArray_DATA(ptables_a);
    c.phase_stride = (int)PyArray_DIM(ptables_a, 1);
    c.tables = (const double *)PyArray_DATA(tables_a);
    c.log_scale = (const double *)PyArray_DATA(log_scale_a);
    c.n_r = (int)PyArray_DIM(tables_a, 1);
    c.n_v = (int)PyArray_DIM(tables_a, 2);
    c.n_a = (int)PyArray_DIM(tables_a, 3);
    c.n_s = (int)PyArray_DIM(tables_a, 4);
    c.sun_nodes = (const double *)PyArray_DATA(sun_nodes_a);
    c.view_nodes = (const double *)PyArray_DATA(view_nodes_a);
    c.psi = (const double *)PyArray_DATA(psi_a);
    c.n_h = (int)PyArray_DIM(psi_a, 0);
    c.n_m = (int)PyArray_DIM(psi_a, 1);
    c.ground_nodes = (const double *)PyArray_DATA(ground_nodes_a);
    c.ground = (const double *)PyArray_DATA(ground_a);
    c.n_g = (int)PyArray_DIM(ground_nodes_a, 0);
    size_t combos = (size_t)c.S * c.F;
    /* A step's slice costs 4 multiply-adds per (azimuth, sun node) and saves 12 per combo
     * (16 corners -> 4): worth it when the combos cover a third of the slice or more (the
     * accurate tables' orders: every node; a view gather has a few azimuths of one sun). */
    size_t slice_size = mode == MODE_TABLE ? (size_t)c.Sc * c.n_a * c.n_s * c.W : 0;
    c.use_slice = mode == MODE_TABLE && 3 * combos >= (size_t)c.n_a * c.n_s;
    double *work = (double *)malloc(sizeof(double) * ((size_t)c.W * 7 + combos * (1 + (size_t)(c.Sc > 0 ? c.Sc : 1))
                                                      + (c.use_slice ? slice_size : 0)));
    if (work == NULL) {
        return PyErr_NoMemory();
    }
    double *out = (double *)PyArray_DATA(out_a);
    const double *ray_r = (const double *)PyArray_DATA(ray_r_a), *ray_mu = (const double *)PyArray_DATA(ray_mu_a);
    const unsigned char *hits = (const unsigned char *)PyArray_DATA(hits_a);
    const double *mu_s = (const double *)PyArray_DATA(mu_s_a), *cos_phi = (const double *)PyArray_DATA(cos_phi_a);
    Py_BEGIN_ALLOW_THREADS
    double *nu = work + (size_t)c.W * 7;
    double *phase = nu + combos;
    double *slice = phase + combos * (size_t)(c.Sc > 0 ? c.Sc : 1);
    for (Py_ssize_t n = begin; n < N; n += stride) {   /* Py_ssize_t: begin + stride may pass INT_MAX */
        march_ray(&c, ray_r[n], ray_mu[n], hits[n] != 0, mu_s + (size_t)n * c.S, cos_phi + (size_t)n * c.F, steps,
                  out + (size_t)n * combos * c.W, work, nu, phase, slice);
    }
    Py_END_ALLOW_THREADS
    free(work);
    Py_RETURN_NONE;
}

static PyMethodDef ms_methods[] = {
    {"transport", ms_transport, METH_VARARGS, "Multiple-scattering transport of rays begin::stride."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef ms_module = {PyModuleDef_HEAD_INIT, "_sky_ms",
                                       "skyaddon multiple-scattering hot loops (see kernels/sky/ms_native.py)", -1,
                                       ms_methods};

PyMODINIT_FUNC PyInit__sky_ms(void)
{
    import_array();
    return PyModule_Create(&ms_module);
}
