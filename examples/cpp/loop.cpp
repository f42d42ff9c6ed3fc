// A fixed-rate 1 kHz loop around capl's C ABI, as a robot client runs it: a small RAII
// wrapper, the reference run (crates/capl-ffi/examples/reference.rs) replayed as the robot's
// joint states and wrenches, every command checked against the Rust controller's bit for bit,
// and the step's latency measured.
//
//   c++ -std=c++17 -O2 -Wall -Wextra -Werror -Icrates/capl-ffi/include examples/cpp/loop.cpp
//       target/debug/libcapl_ffi.a -lpthread -ldl -o loop
//   ./loop MODEL.json REFERENCE.bin [--realtime | --spin]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "capl.h"

namespace capl {

// Owns a controller; construction throws with capl's message, step returns the status.
class Controller {
public:
    Controller(const std::string& model, const std::vector<std::pair<std::string, double>>& settings) {
        std::vector<const char*> names;
        std::vector<double> values;
        for (const auto& s : settings) {
            names.push_back(s.first.c_str());
            values.push_back(s.second);
        }
        if (capl_controller_new(model.c_str(), nullptr, names.data(), values.data(), names.size(), &ctl_) !=
            CAPL_STATUS_OK) {
            throw std::runtime_error(capl_last_error());
        }
        u_.resize(capl_controller_dof(ctl_));
        target_.resize(u_.size());
    }
    Controller(const Controller&) = delete;
    Controller& operator=(const Controller&) = delete;
    ~Controller() { capl_controller_free(ctl_); }

    size_t dof() const { return u_.size(); }
    // One period; the commands are in u() and target().
    CaplStatus step(const double* q, const double* wrench, double dt, CaplStepInfo* info) {
        return capl_controller_step(ctl_, q, u_.size(), wrench, dt, u_.data(), u_.size(), target_.data(), info);
    }
    const std::vector<double>& u() const { return u_; }
    const std::vector<double>& target() const { return target_; }

private:
    CaplController* ctl_ = nullptr;
    std::vector<double> u_, target_;
};

}  // namespace capl

int main(int argc, char** argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s MODEL.json REFERENCE.bin [--realtime | --spin]\n", argv[0]);
        return 2;
    }
    // --realtime: sleep until the next 1 ms period; --spin: wait for it busily, as a loop on a core
    // of its own does (the thread never leaves the core, its caches stay warm).
    const std::string pacing = argc > 3 ? argv[3] : "";
    const bool realtime = pacing == "--realtime", spin = pacing == "--spin";
    if (!pacing.empty() && !realtime && !spin) {
        std::fprintf(stderr, "unknown pacing '%s': give --realtime or --spin\n", pacing.c_str());
        return 2;
    }
    std::ifstream in(argv[2], std::ios::binary);
    char magic[8];
    uint64_t n = 0, steps = 0;
    double dt = 0;
    in.read(magic, 8);
    in.read(reinterpret_cast<char*>(&n), 8);
    in.read(reinterpret_cast<char*>(&steps), 8);
    in.read(reinterpret_cast<char*>(&dt), 8);
    if (!in || std::memcmp(magic, "CAPLREF1", 8) != 0) {
        std::fprintf(stderr, "%s: not a capl reference file\n", argv[2]);
        return 2;
    }
    std::vector<double> rows((3 * n + 6) * steps);
    in.read(reinterpret_cast<char*>(rows.data()), static_cast<std::streamsize>(rows.size() * sizeof(double)));
    if (!in) {
        std::fprintf(stderr, "%s: truncated\n", argv[2]);
        return 2;
    }
    try {
        capl::Controller ctl(argv[1], {{"f_c", 8.0}, {"tool_mass", 0.3}, {"tool_com", 0.03}});
        std::vector<double> latency_us;
        latency_us.reserve(steps);
        uint64_t mismatched = 0;
        auto next = std::chrono::steady_clock::now();
        for (uint64_t k = 0; k < steps; k++) {
            const double* row = rows.data() + k * (3 * n + 6);
            CaplStepInfo info;
            auto t0 = std::chrono::steady_clock::now();
            CaplStatus s = ctl.step(row, row + n, dt, &info);
            auto t1 = std::chrono::steady_clock::now();
            latency_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
            if (s != CAPL_STATUS_OK) {
                std::fprintf(stderr, "step %llu: %s\n", static_cast<unsigned long long>(k), capl_last_error());
                return 1;
            }
            if (std::memcmp(ctl.u().data(), row + n + 6, n * sizeof(double)) != 0 ||
                std::memcmp(ctl.target().data(), row + 2 * n + 6, n * sizeof(double)) != 0) {
                mismatched++;
            }
            next += std::chrono::microseconds(1000);
            if (realtime) {
                std::this_thread::sleep_until(next);
            } else if (spin) {
                while (std::chrono::steady_clock::now() < next) {
                }
            }
        }
        std::sort(latency_us.begin(), latency_us.end());
        auto at = [&](double p) { return latency_us[static_cast<size_t>(p * (latency_us.size() - 1))]; };
        std::printf("%llu steps, %llu commands different from the Rust controller's; step latency p50 %.2f us, "
                    "p99 %.2f us, p99.9 %.2f us, max %.2f us\n",
                    static_cast<unsigned long long>(steps), static_cast<unsigned long long>(mismatched), at(0.5),
                    at(0.99), at(0.999), latency_us.back());
        return mismatched == 0 ? 0 : 1;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "capl: %s\n", e.what());
        return 1;
    }
}
