/* Replays a reference run (crates/capl-ffi/examples/reference.rs) through capl's C ABI and
 * checks that every command equals the Rust controller's, bit for bit; then checks that
 * hostile calls return error statuses with messages.
 *
 *   cc -std=c11 -Wall -Wextra -Werror -Icrates/capl-ffi/include examples/c/replay.c \
 *      target/debug/libcapl_ffi.a -lm -lpthread -ldl -o replay
 *   ./replay MODEL.json REFERENCE.bin
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "capl.h"

static int failures = 0;

static void expect(int ok, const char *what) {
    if (!ok) {
        fprintf(stderr, "FAILED: %s (last error: %s)\n", what, capl_last_error());
        failures++;
    }
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s MODEL.json REFERENCE.bin\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[2], "rb");
    if (!f) {
        perror(argv[2]);
        return 2;
    }
    char magic[8];
    uint64_t n, steps;
    double dt;
    if (fread(magic, 1, 8, f) != 8 || memcmp(magic, "CAPLREF1", 8) != 0 ||
        fread(&n, 8, 1, f) != 1 || fread(&steps, 8, 1, f) != 1 || fread(&dt, 8, 1, f) != 1) {
        fprintf(stderr, "%s: not a capl reference file\n", argv[2]);
        return 2;
    }

    /* The same settings as the reference (by name; gains chosen for the robot settings). */
    const char *names[] = {"f_c", "tool_mass", "tool_com"};
    const double values[] = {8.0, 0.3, 0.03};
    CaplController *ctl = NULL;
    if (capl_controller_new(argv[1], NULL, names, values, 3, &ctl) != CAPL_STATUS_OK) {
        fprintf(stderr, "capl_controller_new: %s\n", capl_last_error());
        return 1;
    }
    expect(capl_controller_dof(ctl) == n, "the controller has the reference's joints");

    size_t record = 3 * n + 6;
    double *row = malloc(record * sizeof(double));
    double *u = malloc(n * sizeof(double));
    double *target = malloc(n * sizeof(double));
    uint64_t mismatched = 0, wiping = 0;
    for (uint64_t k = 0; k < steps; k++) {
        if (fread(row, sizeof(double), record, f) != record) {
            fprintf(stderr, "%s: truncated at step %llu\n", argv[2], (unsigned long long)k);
            return 2;
        }
        const double *q = row, *wrench = row + n, *u_ref = row + n + 6, *target_ref = row + 2 * n + 6;
        CaplStepInfo info;
        CaplStatus s = capl_controller_step(ctl, q, n, wrench, dt, u, n, target, &info);
        if (s != CAPL_STATUS_OK) {
            fprintf(stderr, "step %llu: status %d: %s\n", (unsigned long long)k, (int)s, capl_last_error());
            return 1;
        }
        if (memcmp(u, u_ref, n * sizeof(double)) != 0 || memcmp(target, target_ref, n * sizeof(double)) != 0) {
            mismatched++;
        }
        wiping += info.mode == CAPL_MODE_WIPE;
    }
    fclose(f);
    printf("%llu steps, %llu wiping, %llu commands different from the Rust controller's\n",
           (unsigned long long)steps, (unsigned long long)wiping, (unsigned long long)mismatched);
    expect(mismatched == 0, "every command equals the Rust controller's bit for bit");
    expect(wiping > steps / 2, "the replayed run wipes");

    /* Hostile calls: statuses and messages, never an abort. */
    double q[64] = {0}, w[6] = {0};
    expect(capl_controller_step(NULL, q, n, w, dt, u, n, NULL, NULL) == CAPL_STATUS_NULL_POINTER, "null controller");
    expect(strlen(capl_last_error()) > 0, "a message for the null controller");
    expect(capl_controller_step(ctl, NULL, n, w, dt, u, n, NULL, NULL) == CAPL_STATUS_NULL_POINTER, "null q");
    expect(capl_controller_step(ctl, q, n - 1, w, dt, u, n, NULL, NULL) == CAPL_STATUS_LENGTH, "short q");
    expect(capl_controller_step(ctl, q, n, w, -1.0, u, n, NULL, NULL) == CAPL_STATUS_INVALID_VALUE, "negative dt");
    q[0] = NAN;
    expect(capl_controller_step(ctl, q, n, w, dt, u, n, NULL, NULL) == CAPL_STATUS_FAULT, "NaN joint position");
    expect(strstr(capl_last_error(), "NaN") != NULL, "the fault names the NaN");
    for (uint64_t j = 0; j < n; j++) expect(u[j] == 0.0, "a fault commands zero");
    expect(capl_controller_mode(ctl) == CAPL_MODE_FAULT, "fault mode");
    expect(capl_controller_reset(ctl) == CAPL_STATUS_OK, "reset");
    expect(capl_controller_mode(ctl) == CAPL_MODE_APPROACH, "approach after reset");
    double k_torque = 0.0;
    expect(capl_controller_setting(ctl, "k_torque", &k_torque) == CAPL_STATUS_OK && k_torque > 0.0, "read a chosen gain");
    expect(capl_controller_setting(ctl, "k_tourque", &k_torque) == CAPL_STATUS_SETTING, "unknown setting");
    expect(strstr(capl_last_error(), "k_torque") != NULL, "the message lists the parameters");
    capl_controller_free(ctl);
    capl_controller_free(NULL);

    CaplController *bad = NULL;
    expect(capl_controller_new("/nonexistent/model.json", NULL, NULL, NULL, 0, &bad) == CAPL_STATUS_FILE && bad == NULL, "missing model file");
    const char *wrong[] = {"k_tourque"};
    const double one[] = {1.0};
    expect(capl_controller_new(argv[1], NULL, wrong, one, 1, &bad) == CAPL_STATUS_SETTING, "unknown setting at creation");
    const char *unstable[] = {"latency", "k_torque"};
    const double unstable_values[] = {0.05, 500.0};
    expect(capl_controller_new(argv[1], NULL, unstable, unstable_values, 2, &bad) == CAPL_STATUS_SETTING, "unstable gains");
    expect(strstr(capl_last_error(), "phase margin") != NULL, "the refusal says why");
    expect(capl_controller_new(argv[1], "crates/capl-ffi/include/capl.h", NULL, NULL, 0, &bad) == CAPL_STATUS_ROBOT, "a file that is not a URDF");
    expect(capl_controller_new(argv[1], "datasets/robots/kuka_iiwa7_r800.urdf", NULL, NULL, 0, &bad) == CAPL_STATUS_ROBOT, "a model of another robot");
    expect(capl_controller_new(NULL, NULL, NULL, NULL, 0, &bad) == CAPL_STATUS_NULL_POINTER, "null model path");

    free(row);
    free(u);
    free(target);
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("C ABI: all checks passed (capl %s)\n", capl_version());
    return 0;
}
