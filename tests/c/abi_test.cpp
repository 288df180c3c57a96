// The C++ test program of depthc.hpp (RAII wrappers over depthc.h), run by tests/integration/c_abi.rs with
// the same commands as abi_test.c:
//
//   abi_test_cpp run MODEL H W OUTDIR [SMALL_H SMALL_W]
//                                       the frame of abi_test.c given as f32, KITTI and
//                                       millimetres; each run's input and outputs under OUTDIR;
//                                       a session of SMALL_H x SMALL_W refused (DEPTHC_SHAPE)
//   abi_test_cpp errors OUTDIR          wrong calls, each caught as depthc::Error with its status
//                                       and a message naming the problem
//   abi_test_cpp intrinsics MODEL       depthc_intrinsics into slice__intrinsics_column
#include "depthc.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

namespace {

int checks = 0;

[[noreturn]] void fail(const std::string &what, const std::string &detail) {
    std::cerr << "FAIL: " << what << ": " << detail << "\n";
    std::exit(1);
}

// Runs `call`, which must throw depthc::Error with `status` and a message containing `needle`.
void expect_error(const std::string &what, depthc_status status, const std::string &needle,
                  const std::function<void()> &call) {
    try {
        call();
    } catch (const depthc::Error &e) {
        if (e.status() != status) {
            fail(what, std::string("threw ") + depthc_status_name(e.status()) + ", expected " +
                           depthc_status_name(status) + ": " + e.what());
        }
        if (std::string(e.what()).find(needle) == std::string::npos) {
            fail(what, "the message does not name '" + needle + "': " + e.what());
        }
        ++checks;
        std::cout << "ok: " << what << ": " << e.what() << "\n";
        return;
    }
    fail(what, "did not throw");
}

template <typename T> void write_file(const std::string &dir, const std::string &name,
                                      const std::vector<T> &v) {
    std::ofstream f(dir + "/" + name, std::ios::binary);
    f.write(reinterpret_cast<const char *>(v.data()), std::streamsize(v.size() * sizeof(T)));
    if (!f) {
        fail("writing a result file", dir + "/" + name);
    }
}

// The frame of abi_test.c's make_frame: k/8 m at about 1 pixel in 12.
std::vector<unsigned> make_frame(size_t n) {
    std::vector<unsigned> ks(n);
    unsigned state = 12345u;
    for (size_t i = 0; i < n; ++i) {
        state = state * 1103515245u + 12345u;
        ks[i] = ((state >> 16) % 12u == 0u) ? 8u + (state >> 8) % 513u : 0u;
    }
    return ks;
}

int run_model(const std::string &model_name, size_t h, size_t w, const std::string &outdir,
              size_t small_h, size_t small_w) {
    // Built inside a scope and moved out: the session must outlive the context and model
    // objects it came from.
    depthc::Session session = [&] {
        depthc::Context ctx;
        depthc::Model model(ctx, model_name);
        if (model.input_names() != std::vector<std::string>{"sparse_depth"}) {
            fail("the model's inputs", "this program feeds models with one input (sparse_depth)");
        }
        if (small_h != 0) {
            expect_error("a session too small for the network", DEPTHC_SHAPE,
                         "smaller than the window",
                         [&] { depthc::Session tiny(model, 1, small_h, small_w); });
        }
        depthc::Session s(model, 1, h, w);
        return s;
    }();
    std::vector<depthc::TensorInfo> inputs = session.inputs();
    if (inputs.size() != 1 || inputs[0].shape != std::vector<size_t>{1, 1, h, w}) {
        fail("the planned input shape", "expected [1, 1, H, W]");
    }
    std::vector<unsigned> ks = make_frame(h * w);
    std::vector<float> f32(ks.size());
    std::vector<uint16_t> kitti(ks.size()), mm(ks.size());
    for (size_t i = 0; i < ks.size(); ++i) {
        f32[i] = float(ks[i]) / 8.0f;
        kitti[i] = uint16_t(ks[i] * 32u);
        mm[i] = uint16_t(ks[i] * 125u);
    }
    write_file(outdir, "f32.in", f32);
    write_file(outdir, "kitti.in", kitti);
    write_file(outdir, "millimetres.in", mm);
    const std::vector<depthc::TensorInfo> outputs = session.outputs();
    std::vector<std::vector<float>> first;
    const char *kinds[] = {"f32", "kitti", "millimetres"};
    for (int k = 0; k < 3; ++k) {
        std::vector<std::vector<float>> results;
        std::vector<depthc_output> out;
        for (const depthc::TensorInfo &t : outputs) {
            results.emplace_back(t.size());
        }
        for (size_t i = 0; i < outputs.size(); ++i) {
            out.push_back(depthc::output(outputs[i].name.c_str(), results[i]));
        }
        depthc_input in = k == 0   ? depthc::f32("sparse_depth", f32)
                          : k == 1 ? depthc::kitti_depth("sparse_depth", kitti)
                                   : depthc::millimetres("sparse_depth", mm);
        session.run({in}, out);
        for (size_t i = 0; i < outputs.size(); ++i) {
            write_file(outdir, std::string(kinds[k]) + "." + outputs[i].name, results[i]);
        }
        if (k == 0) {
            first = results;
        } else if (k == 1 && results != first) {
            fail("the KITTI run", "differs from the f32 run");
        }
        ++checks;
        std::cout << "ok: " << kinds[k] << " run\n";
    }
    std::cout << checks << " checks passed\n";
    return 0;
}

int errors(const std::string &outdir) {
    depthc::Context ctx;
    expect_error("a missing model file", DEPTHC_IO, "no/such/file.safetensors",
                 [&] { depthc::Model m(ctx, "no/such/file.safetensors"); });
    std::vector<char> text = {'n', 'o', 't', ' ', 'a', ' ', 'm', 'o', 'd', 'e', 'l', '\n'};
    write_file(outdir, "not_a_model.safetensors", text);
    expect_error("a file that is not a model", DEPTHC_MODEL,
                 "not_a_model.safetensors: not a readable safetensors file",
                 [&] { depthc::Model m(ctx, outdir + "/not_a_model.safetensors"); });
    depthc::Model model(ctx, "ipbasic-fast");
    expect_error("a session of width 0", DEPTHC_INPUT, "dimension 'W' is 0",
                 [&] { depthc::Session s(model, 1, 8, 0); });
    depthc::Session session(model, 1, 8, 12);
    std::vector<float> depth(8 * 12, 0.0f), out(8 * 12);
    std::vector<float> short_depth(8 * 12 - 1, 0.0f);
    session.run({depthc::f32("sparse_depth", depth)}, {depthc::output("depth", out)});
    ++checks;
    expect_error("an input one value short", DEPTHC_INPUT,
                 "input 'sparse_depth': got 95 f32 values", [&] {
                     session.run({depthc::f32("sparse_depth", short_depth)},
                                 {depthc::output("depth", out)});
                 });
    expect_error("a missing input", DEPTHC_INPUT, "input 'sparse_depth': missing",
                 [&] { session.run({}, {depthc::output("depth", out)}); });
    expect_error("an input the model lacks", DEPTHC_INPUT, "input 'lidar': the model has no such",
                 [&] {
                     session.run({depthc::f32("sparse_depth", depth), depthc::f32("lidar", depth)},
                                 {});
                 });
    expect_error("an output the model lacks (wrapper)", DEPTHC_INVALID_ARGUMENT,
                 "no output 'confidence'", [&] { session.output("confidence"); });
    depth[7] = INFINITY;
    expect_error("an infinite depth", DEPTHC_INPUT, "1 NaN or infinite depth value(s)", [&] {
        session.run({depthc::f32("sparse_depth", depth)}, {depthc::output("depth", out)});
    });
    depth[7] = 0.0f;
    expect_error("a null session", DEPTHC_NULL_POINTER, "`session` is a null pointer", [&] {
        depthc::check(depthc_session_run(nullptr, nullptr, 0, nullptr, 0));
    });
    // A moved-from session holds nothing; the moved-to one runs.
    depthc::Session moved = std::move(session);
    moved.run({depthc::f32("sparse_depth", depth)}, {depthc::output("depth", out)});
    ++checks;
    std::cout << checks << " checks passed\n";
    return 0;
}

// MODEL: tests/fixtures/slice__intrinsics_column.safetensors (y = the cameras' cx).
int intrinsics(const std::string &model_path) {
    depthc::Context ctx;
    depthc::Model model(ctx, model_path);
    depthc::Session session(model, 2, 1, 1);
    std::vector<depthc_intrinsics> cameras = {{700.0, 710.0, 600.5, 180.25},
                                              {650.0, 655.0, 610.75, 170.5}};
    std::vector<float> y(session.output("y").size());
    session.run({depthc::intrinsics("k", cameras)}, {depthc::output("y", y)});
    if (y != std::vector<float>{600.5f, 610.75f}) {
        fail("two cameras", "y is not the cameras' cx");
    }
    ++checks;
    cameras[0].fy = 0.0;
    expect_error("a zero focal length", DEPTHC_INPUT, "input 'k': camera 0: fx=700, fy=0",
                 [&] { session.run({depthc::intrinsics("k", cameras)}, {}); });
    std::cout << checks << " checks passed\n";
    return 0;
}

} // namespace

int main(int argc, char **argv) {
    try {
        if ((argc == 6 || argc == 8) && std::strcmp(argv[1], "run") == 0) {
            return run_model(argv[2], size_t(std::atol(argv[3])), size_t(std::atol(argv[4])),
                             argv[5], argc == 8 ? size_t(std::atol(argv[6])) : 0,
                             argc == 8 ? size_t(std::atol(argv[7])) : 0);
        }
        if (argc == 3 && std::strcmp(argv[1], "errors") == 0) {
            return errors(argv[2]);
        }
        if (argc == 3 && std::strcmp(argv[1], "intrinsics") == 0) {
            return intrinsics(argv[2]);
        }
    } catch (const depthc::Error &e) {
        fail("an unexpected depthc::Error", std::string(depthc_status_name(e.status())) + ": " +
                                                e.what());
    }
    std::cerr << "usage: " << argv[0]
              << " run MODEL H W OUTDIR [SMALL_H SMALL_W] | errors OUTDIR | intrinsics MODEL\n";
    return 2;
}
