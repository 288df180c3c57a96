/* The C test program of depthc.h, compiled and run by tests/integration/c_abi.rs.
 *
 *   abi_test run MODEL H W OUTDIR [SMALL_H SMALL_W]
 *                                   runs MODEL (a built-in name or a model file) on one 1 x H x W
 *                                   frame of sparse depth given three ways (f32, KITTI u16,
 *                                   millimetre u16), checks the f32 and KITTI runs agree, and
 *                                   writes each run's input and outputs under OUTDIR for the Rust
 *                                   side to compare with Session::run_into; with SMALL_H SMALL_W,
 *                                   checks that a session of that size is refused (DEPTHC_SHAPE)
 *   abi_test errors OUTDIR          calls the API wrongly and checks each status and message
 *   abi_test intrinsics MODEL       feeds depthc_intrinsics to tests/fixtures/
 *                                   slice__intrinsics_column.safetensors, good and bad
 *
 * Prints one line per check; exits 1 on the first failure. */
#define _POSIX_C_SOURCE 200809L /* clock_gettime under -std=c99 */
#include "depthc.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int checks = 0;

static void fail(const char *what, const char *detail) {
    fprintf(stderr, "FAIL: %s: %s\n", what, detail);
    exit(1);
}

/* Asserts that `got` is `want` and, for a failure, that the last error contains `needle`. */
static void expect(const char *what, depthc_status got, depthc_status want, const char *needle) {
    char detail[4096];
    const char *message = depthc_last_error();
    checks++;
    if (got != want) {
        snprintf(detail, sizeof detail, "returned %s, expected %s (last error: %s)",
                 depthc_status_name(got), depthc_status_name(want), message);
        fail(what, detail);
    }
    if (want != DEPTHC_OK && strstr(message, needle) == NULL) {
        snprintf(detail, sizeof detail, "the message does not name '%s': %s", needle, message);
        fail(what, detail);
    }
    printf("ok: %s%s%s\n", what, want != DEPTHC_OK ? ": " : "", want != DEPTHC_OK ? message : "");
}

static void ok(const char *what, depthc_status got) { expect(what, got, DEPTHC_OK, ""); }

static void write_file(const char *dir, const char *name, const void *data, size_t bytes) {
    char path[4096];
    FILE *f;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "wb");
    if (f == NULL || fwrite(data, 1, bytes, f) != bytes || fclose(f) != 0) {
        fail("writing a result file", path);
    }
}

/* A fixed sparse frame: about 1 pixel in 12 holds k/8 m (k in 8..520: 1 to 65 m), a depth that
 * f32, KITTI (k * 32 / 256) and millimetres (k * 125 / 1000) all hold exactly. */
static void make_frame(size_t n, unsigned *ks) {
    unsigned state = 12345u;
    size_t i;
    for (i = 0; i < n; i++) {
        state = state * 1103515245u + 12345u;
        ks[i] = ((state >> 16) % 12u == 0u) ? 8u + (state >> 8) % 513u : 0u;
    }
}

static size_t product(const size_t *dims, size_t rank) {
    size_t n = 1, i;
    for (i = 0; i < rank; i++) {
        n *= dims[i];
    }
    return n;
}

/* small_h, small_w (when not 0): a size the model's shape rules refuse. */
static int run_model(const char *model_name, size_t h, size_t w, const char *outdir,
                     size_t small_h, size_t small_w) {
    depthc_context *ctx = NULL;
    depthc_model *model = NULL;
    depthc_session *session = NULL;
    size_t n_in = 0, n_out = 0, i, k, frame = h * w, dims[8], rank = 0;
    const char *name = NULL;
    const char *kinds[3] = {"f32", "kitti", "millimetres"};
    unsigned *ks = malloc(frame * sizeof *ks);
    float *depth_f32 = malloc(frame * sizeof *depth_f32);
    uint16_t *depth_kitti = malloc(frame * sizeof *depth_kitti);
    uint16_t *depth_mm = malloc(frame * sizeof *depth_mm);
    float **outputs[3];
    depthc_output *out_desc;
    if (ks == NULL || depth_f32 == NULL || depth_kitti == NULL || depth_mm == NULL) {
        fail("allocating the frame", "out of memory");
    }
    printf("depthc %s\n", depthc_version());
    ok("depthc_context_create", depthc_context_create(&ctx));
    ok("depthc_model_load", depthc_model_load(ctx, model_name, &model));
    ok("depthc_model_input_count", depthc_model_input_count(model, &n_in));
    ok("depthc_model_output_count", depthc_model_output_count(model, &n_out));
    if (n_in != 1) {
        fail("the model's inputs", "this program feeds models with one input (sparse_depth)");
    }
    ok("depthc_model_input_name", depthc_model_input_name(model, 0, &name));
    if (strcmp(name, "sparse_depth") != 0) {
        fail("the model's input", name);
    }
    if (small_h != 0) {
        expect("depthc_session_create(a size too small for the network)",
               depthc_session_create(model, 1, small_h, small_w, &session), DEPTHC_SHAPE,
               "smaller than the window");
    }
    ok("depthc_session_create", depthc_session_create(model, 1, h, w, &session));
    /* The session keeps the model and the context alive. */
    ok("depthc_model_destroy (before the session)", depthc_model_destroy(model));
    ok("depthc_context_destroy (before the session)", depthc_context_destroy(ctx));
    ok("depthc_session_input_shape", depthc_session_input_shape(session, 0, dims, 8, &rank));
    if (rank != 4 || dims[0] != 1 || dims[1] != 1 || dims[2] != h || dims[3] != w) {
        fail("the planned input shape", "expected [1, 1, H, W]");
    }
    ok("depthc_session_output_count", depthc_session_output_count(session, &k));
    if (k != n_out) {
        fail("the session's outputs", "a different count from the model's");
    }

    make_frame(frame, ks);
    for (i = 0; i < frame; i++) {
        depth_f32[i] = (float)ks[i] / 8.0f;
        depth_kitti[i] = (uint16_t)(ks[i] * 32u);
        depth_mm[i] = (uint16_t)(ks[i] * 125u);
    }
    write_file(outdir, "f32.in", depth_f32, frame * sizeof(float));
    write_file(outdir, "kitti.in", depth_kitti, frame * sizeof(uint16_t));
    write_file(outdir, "millimetres.in", depth_mm, frame * sizeof(uint16_t));

    out_desc = calloc(n_out, sizeof *out_desc);
    for (k = 0; k < 3; k++) {
        depthc_input input;
        outputs[k] = calloc(n_out, sizeof(float *));
        for (i = 0; i < n_out; i++) {
            ok("depthc_session_output_name", depthc_session_output_name(session, i, &name));
            ok("depthc_session_output_shape",
               depthc_session_output_shape(session, i, dims, 8, &rank));
            outputs[k][i] = malloc(product(dims, rank) * sizeof(float));
            out_desc[i].name = name;
            out_desc[i].data = outputs[k][i];
            out_desc[i].len = product(dims, rank);
        }
        input.name = "sparse_depth";
        input.kind = k == 0 ? DEPTHC_F32 : k == 1 ? DEPTHC_KITTI_U16 : DEPTHC_MILLIMETRES_U16;
        input.data = k == 0 ? (const void *)depth_f32
                            : k == 1 ? (const void *)depth_kitti : (const void *)depth_mm;
        input.len = frame;
        ok(kinds[k], depthc_session_run(session, &input, 1, out_desc, n_out));
        for (i = 0; i < n_out; i++) {
            char file[512];
            snprintf(file, sizeof file, "%s.%s", kinds[k], out_desc[i].name);
            write_file(outdir, file, out_desc[i].data, out_desc[i].len * sizeof(float));
        }
    }
    /* KITTI values are depth * 256: the GPU conversion gives the f32 frame exactly, so the
     * outputs are the same bits. */
    for (i = 0; i < n_out; i++) {
        size_t j, nonzero = 0;
        for (j = 0; j < out_desc[i].len; j++) {
            if (memcmp(&outputs[0][i][j], &outputs[1][i][j], sizeof(float)) != 0) {
                fail("the KITTI run", "differs from the f32 run");
            }
            if (!isfinite(outputs[0][i][j])) {
                fail("the f32 run", "gave a value that is not finite");
            }
            nonzero += outputs[0][i][j] != 0.0f;
        }
        if (nonzero == 0) {
            fail("the f32 run", "gave an output of zeros");
        }
        checks++;
        printf("ok: %s: KITTI run equals f32 run, %lu of %lu values non-zero\n", out_desc[i].name,
               (unsigned long)nonzero, (unsigned long)out_desc[i].len);
    }
    ok("depthc_session_destroy", depthc_session_destroy(session));
    for (k = 0; k < 3; k++) {
        for (i = 0; i < n_out; i++) {
            free(outputs[k][i]);
        }
        free(outputs[k]);
    }
    free(out_desc);
    free(ks);
    free(depth_f32);
    free(depth_kitti);
    free(depth_mm);
    printf("%d checks passed\n", checks);
    return 0;
}

/* Two threads on one session: the runner runs it over and over while the prober's runs must
 * each return DEPTHC_OK or DEPTHC_BUSY, until one has been BUSY (or 20 s pass). */
struct shared_session {
    depthc_session *session;
    const depthc_input *input;
    const depthc_output *output;
    pthread_mutex_t lock;
    int done;
    depthc_status unexpected; /* a status other than OK or BUSY, from either thread */
};

static double seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

static void *runner(void *arg) {
    struct shared_session *s = arg;
    float out[512];
    depthc_output mine = *s->output; /* its own buffer: the prober writes the other */
    int done = 0;
    mine.data = out;
    while (!done) {
        depthc_status r = depthc_session_run(s->session, s->input, 1, &mine, 1);
        pthread_mutex_lock(&s->lock);
        if (r != DEPTHC_OK && r != DEPTHC_BUSY) {
            s->unexpected = r;
        }
        done = s->done;
        pthread_mutex_unlock(&s->lock);
    }
    return NULL;
}

static void busy_session(depthc_session *session, const depthc_input *input,
                         const depthc_output *output) {
    struct shared_session s;
    pthread_t thread;
    double start = seconds();
    int busy = 0, runs = 0;
    char busy_message[1024] = "";
    s.session = session;
    s.input = input;
    s.output = output;
    s.done = 0;
    s.unexpected = DEPTHC_OK;
    pthread_mutex_init(&s.lock, NULL);
    if (pthread_create(&thread, NULL, runner, &s) != 0) {
        fail("busy session", "pthread_create failed");
    }
    while (!busy && seconds() - start < 20.0) {
        depthc_status r = depthc_session_run(session, input, 1, output, 1);
        runs++;
        if (r == DEPTHC_BUSY) {
            busy = 1;
            snprintf(busy_message, sizeof busy_message, "%s", depthc_last_error());
        } else if (r != DEPTHC_OK) {
            s.unexpected = r;
            break;
        }
    }
    pthread_mutex_lock(&s.lock);
    s.done = 1;
    pthread_mutex_unlock(&s.lock);
    pthread_join(thread, NULL);
    pthread_mutex_destroy(&s.lock);
    if (s.unexpected != DEPTHC_OK) {
        fail("busy session", depthc_status_name(s.unexpected));
    }
    if (!busy) {
        fail("busy session", "no run returned DEPTHC_BUSY while another thread ran the session");
    }
    if (strstr(busy_message, "another thread is running this session") == NULL) {
        fail("busy session: the message", busy_message);
    }
    checks++;
    printf("ok: a run while another thread runs the session (after %d runs, %.2f s): %s\n", runs,
           seconds() - start, busy_message);
}

static int errors(const char *outdir) {
    enum { H = 8, W = 12 };
    depthc_context *ctx = NULL;
    depthc_model *model = NULL;
    depthc_session *session = NULL;
    float depth[H * W] = {0}, out[H * W + 1]; /* one spare, for the too-long output */
    uint16_t words[H * W] = {0};
    size_t count = 0, dims[4], rank = 0;
    const char *name = NULL;
    char path[4096];
    depthc_input input = {"sparse_depth", DEPTHC_F32, depth, H * W};
    depthc_output output = {"depth", out, H * W};
    depthc_input bad_in;
    depthc_output bad_out;
    depthc_intrinsics camera = {700.0, 700.0, 6.0, 4.0};

    /* Null pointers: each message names the parameter. */
    expect("context_create(NULL)", depthc_context_create(NULL), DEPTHC_NULL_POINTER, "`out`");
    ok("depthc_context_create", depthc_context_create(&ctx));
    model = (depthc_model *)&count; /* a stale value the failed call must clear */
    expect("model_load(NULL context)",
           depthc_model_load(NULL, "ipbasic-gaussian-extrapolate", &model), DEPTHC_NULL_POINTER,
           "`context`");
    if (model != NULL) {
        fail("model_load(NULL context)", "left *out as it was instead of NULL");
    }
    expect("model_load(NULL name)", depthc_model_load(ctx, NULL, &model), DEPTHC_NULL_POINTER,
           "`name_or_path`");
    expect("model_load(NULL out)", depthc_model_load(ctx, "ipbasic-fast", NULL),
           DEPTHC_NULL_POINTER, "`out`");
    expect("model_input_count(NULL)", depthc_model_input_count(NULL, &count),
           DEPTHC_NULL_POINTER, "`model`");

    /* Files that are not models. */
    expect("model_load(missing file)", depthc_model_load(ctx, "no/such/model.safetensors", &model),
           DEPTHC_IO, "no/such/model.safetensors");
    snprintf(path, sizeof path, "%s/not_a_model.safetensors", outdir);
    write_file(outdir, "not_a_model.safetensors", "this is text, not a model\n", 26);
    expect("model_load(a text file)", depthc_model_load(ctx, path, &model), DEPTHC_MODEL,
           "not_a_model.safetensors");
    expect("model_load(a text file): the message says why",
           depthc_model_load(ctx, path, &model), DEPTHC_MODEL, "not a readable safetensors file");

    ok("depthc_model_load", depthc_model_load(ctx, "ipbasic-gaussian-extrapolate", &model));
    expect("model_input_name(index 1 of 1)", depthc_model_input_name(model, 1, &name),
           DEPTHC_INVALID_ARGUMENT, "index 1 is out of range: there are 1 model inputs");

    /* Sizes the model cannot be planned for. */
    expect("session_create(h = 0)", depthc_session_create(model, 1, 0, W, &session), DEPTHC_INPUT,
           "dimension 'H' is 0");
    expect("session_create(h * w past 2^32)",
           depthc_session_create(model, 1, (size_t)1 << 20, (size_t)1 << 20, &session),
           DEPTHC_LIMIT, "1048576 x 1048576");
    expect("session_create(over the device's buffer limit)",
           depthc_session_create(model, 1, 40000, 40000, &session), DEPTHC_LIMIT,
           "over the storage-binding limit");
    expect("session_create(NULL model)", depthc_session_create(NULL, 1, H, W, &session),
           DEPTHC_NULL_POINTER, "`model`");
    ok("depthc_session_create", depthc_session_create(model, 1, H, W, &session));
    expect("session_input_shape(dims too small)",
           depthc_session_input_shape(session, 0, dims, 2, &rank), DEPTHC_INVALID_ARGUMENT,
           "holds 2 dimensions");
    if (rank != 4) {
        fail("session_input_shape(dims too small)", "did not set *rank");
    }
    ok("session_input_shape(NULL dims): the rank alone",
       depthc_session_input_shape(session, 0, NULL, 0, &rank));

    ok("depthc_session_run", depthc_session_run(session, &input, 1, &output, 1));

    /* Wrong buffer lengths. */
    bad_in = input;
    bad_in.len = H * W - 1;
    expect("run(input one value short)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INPUT, "input 'sparse_depth': got 95 f32 values");
    bad_out = output;
    bad_out.len = H * W + 1;
    expect("run(output one value long)", depthc_session_run(session, &input, 1, &bad_out, 1),
           DEPTHC_INPUT, "output slice holds 97 f32 values");
    bad_in = input;
    bad_in.kind = DEPTHC_KITTI_U16;
    bad_in.data = words;
    bad_in.len = H * W / 2;
    expect("run(KITTI input of half the frame)",
           depthc_session_run(session, &bad_in, 1, &output, 1), DEPTHC_INPUT,
           "got 48 KITTI u16 depth values");
    bad_in = input;
    bad_in.kind = DEPTHC_INTRINSICS;
    bad_in.data = &camera;
    bad_in.len = 1;
    expect("run(intrinsics for a depth map)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INPUT, "sparse_depth");

    /* Names: a missing input, an unknown input, an unknown output. */
    expect("run(no inputs)", depthc_session_run(session, NULL, 0, &output, 1), DEPTHC_INPUT,
           "input 'sparse_depth': missing");
    bad_in = input;
    bad_in.name = "rgb";
    expect("run(an input the model lacks)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INPUT, "input 'rgb': the model has no such input");
    bad_out = output;
    bad_out.name = "confidence";
    expect("run(an output the model lacks)", depthc_session_run(session, &input, 1, &bad_out, 1),
           DEPTHC_INPUT, "'confidence': the model has no such output (outputs: depth)");

    /* Null pointers and other unusable arguments of a run. */
    expect("run(NULL session)", depthc_session_run(NULL, &input, 1, &output, 1),
           DEPTHC_NULL_POINTER, "`session`");
    expect("run(NULL inputs, count 1)", depthc_session_run(session, NULL, 1, &output, 1),
           DEPTHC_NULL_POINTER, "`inputs` is a null pointer, with length 1");
    bad_in = input;
    bad_in.data = NULL;
    expect("run(NULL input data)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_NULL_POINTER, "`inputs[0].data`");
    bad_in = input;
    bad_in.name = NULL;
    expect("run(NULL input name)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_NULL_POINTER, "`inputs[0].name`");
    bad_out = output;
    bad_out.data = NULL;
    expect("run(NULL output data)", depthc_session_run(session, &input, 1, &bad_out, 1),
           DEPTHC_NULL_POINTER, "`outputs[0].data`");
    bad_in = input;
    bad_in.kind = 7;
    expect("run(unknown input kind)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INVALID_ARGUMENT, "`inputs[0].kind` is 7");
    bad_in = input;
    bad_in.data = (const char *)depth + 1;
    bad_in.len = H * W - 1;
    expect("run(misaligned input)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INVALID_ARGUMENT, "`inputs[0].data` is not aligned to 4 bytes");
    bad_out = output;
    bad_out.data = depth;
    expect("run(output over the input)", depthc_session_run(session, &input, 1, &bad_out, 1),
           DEPTHC_INVALID_ARGUMENT, "`outputs[0].data` overlaps `inputs[0].data`");
    bad_in = input;
    bad_in.name = "sparse_\xff";
    expect("run(a name that is not UTF-8)", depthc_session_run(session, &bad_in, 1, &output, 1),
           DEPTHC_INVALID_ARGUMENT, "`inputs[0].name` is not UTF-8");

    /* Values a depth map cannot hold. */
    depth[3 * W + 5] = NAN;
    expect("run(NaN depth)", depthc_session_run(session, &input, 1, &output, 1), DEPTHC_INPUT,
           "1 NaN or infinite depth value(s) (first at row 3, column 5)");
    depth[3 * W + 5] = -2.0f;
    expect("run(negative depth)", depthc_session_run(session, &input, 1, &output, 1),
           DEPTHC_INPUT, "1 negative depth value(s) (first -2 m at row 3, column 5)");
    depth[3 * W + 5] = 0.0f;

    /* The session still runs after every refusal, and no panic leaves the library. */
    ok("run after the refusals", depthc_session_run(session, &input, 1, &output, 1));
    busy_session(session, &input, &output);
    expect("depthc_test_panic", depthc_test_panic(), DEPTHC_PANIC,
           "depthc panicked (a bug; the call was abandoned): the panic depthc_test_panic raises");
    if (strcmp(depthc_status_name(DEPTHC_SHAPE), "DEPTHC_SHAPE") != 0 ||
        strcmp(depthc_status_name(99), "(unknown status)") != 0) {
        fail("depthc_status_name", "wrong names");
    }
    ok("destroy(NULL) is a no-op", depthc_session_destroy(NULL));
    ok("depthc_session_destroy", depthc_session_destroy(session));
    ok("depthc_model_destroy", depthc_model_destroy(model));
    ok("depthc_context_destroy", depthc_context_destroy(ctx));
    printf("%d checks passed\n", checks);
    return 0;
}

/* MODEL: tests/fixtures/slice__intrinsics_column.safetensors, y [2, 1] = column 2 (cx) of
 * its input k [2, 4]. */
static int intrinsics(const char *model_path) {
    depthc_context *ctx = NULL;
    depthc_model *model = NULL;
    depthc_session *session = NULL;
    depthc_intrinsics cameras[2] = {{700.0, 710.0, 600.5, 180.25}, {650.0, 655.0, 610.75, 170.5}};
    float y[2] = {0.0f, 0.0f};
    depthc_input input = {"k", DEPTHC_INTRINSICS, cameras, 2};
    depthc_output output = {"y", y, 2};
    ok("depthc_context_create", depthc_context_create(&ctx));
    ok("depthc_model_load", depthc_model_load(ctx, model_path, &model));
    ok("depthc_session_create", depthc_session_create(model, 2, 1, 1, &session));
    ok("run(two cameras)", depthc_session_run(session, &input, 1, &output, 1));
    if (y[0] != 600.5f || y[1] != 610.75f) {
        fail("run(two cameras)", "y is not the cameras' cx");
    }
    input.len = 1;
    expect("run(one camera for two)", depthc_session_run(session, &input, 1, &output, 1),
           DEPTHC_INPUT, "input 'k': got 4 intrinsics values (4 per camera)");
    input.len = 2;
    cameras[1].fx = -650.0;
    expect("run(a negative focal length)", depthc_session_run(session, &input, 1, &output, 1),
           DEPTHC_INPUT, "input 'k': camera 1: fx=-650");
    cameras[1].fx = 650.0;
    cameras[0].cy = NAN;
    expect("run(a NaN principal point)", depthc_session_run(session, &input, 1, &output, 1),
           DEPTHC_INPUT, "intrinsics need four finite numbers");
    ok("depthc_session_destroy", depthc_session_destroy(session));
    ok("depthc_model_destroy", depthc_model_destroy(model));
    ok("depthc_context_destroy", depthc_context_destroy(ctx));
    printf("%d checks passed\n", checks);
    return 0;
}

int main(int argc, char **argv) {
    if ((argc == 6 || argc == 8) && strcmp(argv[1], "run") == 0) {
        return run_model(argv[2], (size_t)atol(argv[3]), (size_t)atol(argv[4]), argv[5],
                         argc == 8 ? (size_t)atol(argv[6]) : 0,
                         argc == 8 ? (size_t)atol(argv[7]) : 0);
    }
    if (argc == 3 && strcmp(argv[1], "errors") == 0) {
        return errors(argv[2]);
    }
    if (argc == 3 && strcmp(argv[1], "intrinsics") == 0) {
        return intrinsics(argv[2]);
    }
    fprintf(stderr,
            "usage: %s run MODEL H W OUTDIR [SMALL_H SMALL_W] | errors OUTDIR | intrinsics MODEL\n",
            argv[0]);
    return 2;
}
