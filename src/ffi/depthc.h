/*
 * depthc.h: the C ABI of depthc, a LiDAR depth-completion inference engine (WGSL compute
 * shaders through wgpu, on any Vulkan device).
 *
 * Build the library with the cargo feature `capi` (README.md, "C and C++"):
 *     cargo rustc --lib --release --features capi --crate-type cdylib   -> target/release/libdepthc.so
 *     cc app.c -Isrc/ffi -Ltarget/release -ldepthc
 *
 * Written by hand, beside the Rust files in src/ffi/ it declares; tests/integration/c_abi.rs checks that every
 * prototype, struct field and enumerator here matches the Rust side.
 *
 * Conventions:
 * - Every function returns a depthc_status (depthc_last_error, depthc_status_name and
 *   depthc_version return strings). On failure, depthc_last_error() gives a message naming the
 *   problem (the function, the parameter, input, file, shape or limit), kept per thread.
 * - Handles are opaque pointers, created by depthc_*_create / depthc_model_load into an
 *   out-parameter (set to NULL when the call fails) and released by depthc_*_destroy (NULL is
 *   accepted and ignored). They may be destroyed in any order: a session keeps its model, and a
 *   model its context, alive.
 * - Buffer lengths are element counts, passed explicitly and checked against the session's
 *   planned shapes. A NULL pointer where one is needed is refused (DEPTHC_NULL_POINTER).
 * - No panic crosses the boundary: one inside depthc returns DEPTHC_PANIC.
 * - Threads: a context and a model may be used from any number of threads at once. A session
 *   is run by one thread at a time (a second thread gets DEPTHC_BUSY); make one per thread.
 *   Runs of several sessions on one context are serialised on the device.
 */
#ifndef DEPTHC_H
#define DEPTHC_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* What every function returns. */
typedef enum depthc_status {
    DEPTHC_OK = 0,
    /* An argument of the call itself is unusable: unknown input kind, a string that is not
     * UTF-8, a misaligned or overlapping buffer, an index out of range, dims too small. */
    DEPTHC_INVALID_ARGUMENT = 1,
    /* A pointer that must not be NULL was NULL. */
    DEPTHC_NULL_POINTER = 2,
    /* An input or output is missing, unknown to the model, of the wrong length or shape, or
     * holds values the model cannot take (NaN, negative depth). */
    DEPTHC_INPUT = 3,
    /* A shape rule of the model refused the size a session was planned for. */
    DEPTHC_SHAPE = 4,
    /* A size exceeds a device limit (the message gives the sizes). */
    DEPTHC_LIMIT = 5,
    /* A file could not be read (or names neither a file nor a built-in model). */
    DEPTHC_IO = 6,
    /* A model file is malformed, or its graph invalid. */
    DEPTHC_MODEL = 7,
    /* The device refused an operation (validation). */
    DEPTHC_GPU = 8,
    /* No usable Vulkan adapter. */
    DEPTHC_NO_ADAPTER = 9,
    /* The GPU did not finish in time. */
    DEPTHC_TIMEOUT = 10,
    /* Another thread is running this session. */
    DEPTHC_BUSY = 11,
    /* depthc panicked (a bug); the call was abandoned. */
    DEPTHC_PANIC = 12,
    /* The device was lost: destroy the context (and what was made on it) and create another. */
    DEPTHC_DEVICE_LOST = 13,
    /* A device allocation failed; the context stays usable. */
    DEPTHC_OUT_OF_MEMORY = 14
} depthc_status;

/* How an input's buffer is read (depthc_input.kind). */
typedef enum depthc_input_kind {
    /* float values in the model's units (depth in metres), row-major. */
    DEPTHC_F32 = 0,
    /* uint16_t KITTI depth: metres = value / 256, 0 = no measurement; converted on the GPU. */
    DEPTHC_KITTI_U16 = 1,
    /* uint16_t ROS REP 118 16UC1 depth: millimetres, 0 = invalid; converted on the GPU. */
    DEPTHC_MILLIMETRES_U16 = 2,
    /* depthc_intrinsics, one per batch item, for an input of shape [N, 4]. */
    DEPTHC_INTRINSICS = 3
} depthc_input_kind;

/* Opaque handles. */
typedef struct depthc_context depthc_context;
typedef struct depthc_model depthc_model;
typedef struct depthc_session depthc_session;

/* Pinhole intrinsics in pixels (pixel centres at integer coordinates: KITTI, OpenCV). */
typedef struct depthc_intrinsics {
    double fx;
    double fy;
    double cx;
    double cy;
} depthc_intrinsics;

/* One graph input, read from the caller's memory during depthc_session_run. */
typedef struct depthc_input {
    const char *name;  /* the graph input's name, e.g. "sparse_depth" */
    int32_t kind;      /* a depthc_input_kind */
    const void *data;  /* len elements of the kind's type */
    size_t len;        /* elements: floats, uint16_t values or depthc_intrinsics */
} depthc_input;

/* One graph output, written into the caller's memory by depthc_session_run. */
typedef struct depthc_output {
    const char *name;  /* the graph output's name, e.g. "depth" */
    float *data;       /* len floats, overlapping no other buffer of the run */
    size_t len;        /* the element count of the output's planned shape */
} depthc_output;

/* ---- Errors and version ------------------------------------------------------------------ */

/* The message of the last call on this thread that failed ("" before any). Valid until the next
 * failing call on this thread. */
const char *depthc_last_error(void);

/* The enumerator's name of a status ("DEPTHC_INPUT"), or "(unknown status)". */
const char *depthc_status_name(int32_t status);

/* The library's version, "MAJOR.MINOR.PATCH". */
const char *depthc_version(void);

/* Panics inside the library on purpose and returns DEPTHC_PANIC: shows the boundary holds. */
depthc_status depthc_test_panic(void);

/* ---- Context: one device ----------------------------------------------------------------- */

/* Opens the best Vulkan adapter, or the one the environment variable DEPTHC_ADAPTER names (an
 * index, or part of its name). */
depthc_status depthc_context_create(depthc_context **out);

depthc_status depthc_context_destroy(depthc_context *context);

/* ---- Model ------------------------------------------------------------------------------- */

/* Loads a built-in model by name ("ipbasic-gaussian-extrapolate", "ipbasic-fast",
 * "ipbasic-multiscale") or a model file (UTF-8 path; convert checkpoints with
 * weights-format/tools/convert.py). */
depthc_status depthc_model_load(const depthc_context *context, const char *name_or_path,
                                depthc_model **out);

depthc_status depthc_model_destroy(depthc_model *model);

depthc_status depthc_model_input_count(const depthc_model *model, size_t *count);
depthc_status depthc_model_output_count(const depthc_model *model, size_t *count);

/* Names in declaration order; the strings live as long as the model. */
depthc_status depthc_model_input_name(const depthc_model *model, size_t index, const char **name);
depthc_status depthc_model_output_name(const depthc_model *model, size_t index, const char **name);

/* ---- Session: a model planned for one size ----------------------------------------------- */

/* Plans the model for frames of n x h x w: every input's shape from its declaration ([N, 1, H,
 * W] for depth, [N, 4] for intrinsics, ...); allocates every buffer once. */
depthc_status depthc_session_create(const depthc_model *model, size_t n, size_t h, size_t w,
                                    depthc_session **out);

depthc_status depthc_session_destroy(depthc_session *session);

depthc_status depthc_session_input_count(const depthc_session *session, size_t *count);
depthc_status depthc_session_output_count(const depthc_session *session, size_t *count);

/* Names in declaration order; the strings live as long as the session. */
depthc_status depthc_session_input_name(const depthc_session *session, size_t index,
                                        const char **name);
depthc_status depthc_session_output_name(const depthc_session *session, size_t index,
                                         const char **name);

/* The planned shape of an input or output: its rank into *rank and, unless dims is NULL, its
 * dimensions into dims (room for capacity; fewer than the rank is DEPTHC_INVALID_ARGUMENT, with
 * *rank set). dims = NULL asks for the rank alone. A buffer's len is the dimensions' product. */
depthc_status depthc_session_input_shape(const depthc_session *session, size_t index,
                                         size_t *dims, size_t capacity, size_t *rank);
depthc_status depthc_session_output_shape(const depthc_session *session, size_t index,
                                          size_t *dims, size_t capacity, size_t *rank);

/* Runs the model: every graph input from inputs, the outputs named in outputs (any subset)
 * written into the caller's buffers. One upload per input, one submission, one readback. */
depthc_status depthc_session_run(depthc_session *session, const depthc_input *inputs,
                                 size_t input_count, const depthc_output *outputs,
                                 size_t output_count);

#ifdef __cplusplus
}
#endif

#endif /* DEPTHC_H */
