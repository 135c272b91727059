/* A C host for FMI 2.0 and 3.0 Co-Simulation FMUs (mgrs_fmu.fmi.host.c_host compiles and
 * runs it): no Python of its own, each FMU's library opened with dlopen(RTLD_NOW | RTLD_LOCAL)
 * as real hosts do, so what it shows is what a C or C++ tool will see.
 *
 * usage: fmi_host [-q] [-t] STEP N_STEPS FMU [FMU ...]
 *   FMU = VERSION,DIR,MODEL,TOKEN[,rVR=VALUE|iVR=VALUE ...][,VR ...]
 *   VERSION 2 or 3; DIR the unzipped FMU; rVR=VALUE / iVR=VALUE set a Real / Integer before
 *   initialisation; VR a Real to print.
 * Every FMU is instantiated and initialised in the order given, then all are stepped
 * together N_STEPS times by STEP; after initialisation and after each step one line
 * prints the listed Reals of every FMU that runs (%.17g, space separated). An FMU whose
 * instantiation or initialisation fails is reported on stderr ("FMU k: ...") and left out;
 * the exit status is then 1 once the others have run, 0 if all ran, 2 on a usage error.
 * With -q only the lines after initialisation and after the last step are printed (the
 * outputs are still read after every step). The
 * wall time of the stepping loop goes to stderr: "stepped N steps in S s". With -t each FMU
 * is instantiated, initialised, stepped and freed in a thread of its own, all at once (as
 * libcosim's worker pool and OMSimulator's parallel mode call FMUs); its outputs are kept
 * and printed after the threads are joined, in the lines the sequential run prints. 
 * The last line on stdout is "freed" once every FMI call has returned. */
#include <dlfcn.h>
#include <pthread.h>
#include <time.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAX_FMUS 16
#define MAX_VRS 64

typedef struct {
    int version, ok, n_out, n_set;
    char dir[4096], model[256], token[256];
    unsigned int out[MAX_VRS], set_vr[MAX_VRS];
    char set_kind[MAX_VRS];
    double set_value[MAX_VRS];
    void *lib, *c;
    fmi2DoStepTYPE *doStep2;
    fmi2GetRealTYPE *getReal2;
    fmi3DoStepTYPE *doStep3;
    fmi3GetFloat64TYPE *getFloat64;
    fmi2TerminateTYPE *terminate2;
    fmi2FreeInstanceTYPE *free2;
    fmi3TerminateTYPE *terminate3;
    fmi3FreeInstanceTYPE *free3;
} Fmu;

static void log_fmi2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                 fmi2String message, ...) {
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    fprintf(stderr, "[%s] %s: %s\n", category ? category : "(null category)", name ? name : "", text);
    (void)env; (void)status;
}

static void log_fmi3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    fprintf(stderr, "[%s] %s: %s\n", category ? category : "(null category)", (const char *)env, message);
    (void)status;
}

static int parse(Fmu *f, char *spec) {
    char *save = NULL, *item = strtok_r(spec, ",", &save);
    for (int field = 0; item; field++, item = strtok_r(NULL, ",", &save)) {
        if (field == 0) f->version = atoi(item);
        else if (field == 1) snprintf(f->dir, sizeof f->dir, "%s", item);
        else if (field == 2) snprintf(f->model, sizeof f->model, "%s", item);
        else if (field == 3) snprintf(f->token, sizeof f->token, "%s", item);
        else if ((item[0] == 'r' || item[0] == 'i') && strchr(item, '=')) {
            f->set_kind[f->n_set] = item[0];
            f->set_vr[f->n_set] = (unsigned)atoi(item + 1);
            f->set_value[f->n_set++] = atof(strchr(item, '=') + 1);
        } else {
            f->out[f->n_out++] = (unsigned)atoi(item);
        }
    }
    return f->version == 2 || f->version == 3;
}

#define SYM(lib, T, name) T *name = (T *)dlsym(lib, #name); if (!name) { fprintf(stderr, "FMU %d: missing %s\n", k, #name); return 0; }

static int start(Fmu *f, int k) {
    char path[8192];
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", f->dir, f->version == 2 ? "linux64" : "x86_64-linux", f->model);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "FMU %d: dlopen: %s\n", k, dlerror()); return 0; }
    if (f->version == 2) {
        static fmi2CallbackFunctions cb = {log_fmi2, calloc, free, NULL, NULL};
        char uri[8192];
        snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
        SYM(f->lib, fmi2InstantiateTYPE, fmi2Instantiate)
        SYM(f->lib, fmi2SetupExperimentTYPE, fmi2SetupExperiment)
        SYM(f->lib, fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
        SYM(f->lib, fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
        SYM(f->lib, fmi2SetRealTYPE, fmi2SetReal)
        SYM(f->lib, fmi2SetIntegerTYPE, fmi2SetInteger)
        SYM(f->lib, fmi2DoStepTYPE, fmi2DoStep)
        SYM(f->lib, fmi2GetRealTYPE, fmi2GetReal)
        SYM(f->lib, fmi2TerminateTYPE, fmi2Terminate)
        SYM(f->lib, fmi2FreeInstanceTYPE, fmi2FreeInstance)
        f->doStep2 = fmi2DoStep; f->getReal2 = fmi2GetReal; f->terminate2 = fmi2Terminate; f->free2 = fmi2FreeInstance;
        char name[32];
        snprintf(name, sizeof name, "fmu%d", k);
        f->c = fmi2Instantiate(name, fmi2CoSimulation, f->token, uri, &cb, fmi2False, fmi2False);
        if (!f->c) { fprintf(stderr, "FMU %d: fmi2Instantiate returned NULL\n", k); return 0; }
        for (int i = 0; i < f->n_set; i++) {
            fmi2Status s;
            if (f->set_kind[i] == 'r') s = fmi2SetReal(f->c, &f->set_vr[i], 1, &f->set_value[i]);
            else { fmi2Integer v = (fmi2Integer)f->set_value[i]; s = fmi2SetInteger(f->c, &f->set_vr[i], 1, &v); }
            if (s > fmi2Warning) { fprintf(stderr, "FMU %d: set failed (%d)\n", k, s); return 0; }
        }
        fmi2Status s = fmi2SetupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        if (s <= fmi2Warning) s = fmi2EnterInitializationMode(f->c);
        if (s <= fmi2Warning) s = fmi2ExitInitializationMode(f->c);
        if (s > fmi2Warning) { fprintf(stderr, "FMU %d: initialisation returned status %d\n", k, s); return 0; }
    } else {
        SYM(f->lib, fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
        SYM(f->lib, fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
        SYM(f->lib, fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode)
        SYM(f->lib, fmi3SetFloat64TYPE, fmi3SetFloat64)
        SYM(f->lib, fmi3SetInt32TYPE, fmi3SetInt32)
        SYM(f->lib, fmi3DoStepTYPE, fmi3DoStep)
        SYM(f->lib, fmi3GetFloat64TYPE, fmi3GetFloat64)
        SYM(f->lib, fmi3TerminateTYPE, fmi3Terminate)
        SYM(f->lib, fmi3FreeInstanceTYPE, fmi3FreeInstance)
        f->doStep3 = fmi3DoStep; f->getFloat64 = fmi3GetFloat64; f->terminate3 = fmi3Terminate; f->free3 = fmi3FreeInstance;
        char resources[8192];
        snprintf(resources, sizeof resources, "%s/resources/", f->dir);
        static char names[MAX_FMUS][32];
        snprintf(names[k], sizeof names[k], "fmu%d", k);
        f->c = fmi3InstantiateCoSimulation(names[k], f->token, resources, fmi3False, fmi3False, fmi3False, fmi3False,
                                           NULL, 0, names[k], log_fmi3, NULL);
        if (!f->c) { fprintf(stderr, "FMU %d: fmi3InstantiateCoSimulation returned NULL\n", k); return 0; }
        for (int i = 0; i < f->n_set; i++) {
            fmi3Status s;
            if (f->set_kind[i] == 'r') s = fmi3SetFloat64(f->c, &f->set_vr[i], 1, &f->set_value[i], 1);
            else { fmi3Int32 v = (fmi3Int32)f->set_value[i]; s = fmi3SetInt32(f->c, &f->set_vr[i], 1, &v, 1); }
            if (s > fmi3Warning) { fprintf(stderr, "FMU %d: set failed (%d)\n", k, s); return 0; }
        }
        fmi3Status s = fmi3EnterInitializationMode(f->c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
        if (s <= fmi3Warning) s = fmi3ExitInitializationMode(f->c);
        if (s > fmi3Warning) { fprintf(stderr, "FMU %d: initialisation returned status %d\n", k, s); return 0; }
    }
    return 1;
}

static void print_outputs(Fmu *fmus, int n, int print) {
    int first = 1;
    for (int k = 0; k < n; k++) {
        Fmu *f = &fmus[k];
        if (!f->ok || !f->n_out) continue;
        double v[MAX_VRS];
        int s = f->version == 2 ? (int)f->getReal2(f->c, f->out, f->n_out, v)
                                : (int)f->getFloat64(f->c, f->out, f->n_out, v, f->n_out);
        if (s > 1) { fprintf(stderr, "FMU %d: get failed (%d)\n", k, s); f->ok = 0; continue; }
        for (int i = 0; print && i < f->n_out; i++) { printf(first ? "%.17g" : " %.17g", v[i]); first = 0; }
    }
    if (print) printf("\n");
}

/* One FMU's whole life in a thread of its own (-t): its outputs after initialisation and
 * after each step go to rows[(i + 1) * n_out + j]. */
typedef struct {
    Fmu *f;
    int k, n_steps;
    double step, *rows;
    int rows_done; /* rows filled: 1 + the steps taken */
} Job;

static int read_outputs(Fmu *f, double *v) {
    if (!f->n_out) return 1;
    int s = f->version == 2 ? (int)f->getReal2(f->c, f->out, f->n_out, v)
                            : (int)f->getFloat64(f->c, f->out, f->n_out, v, f->n_out);
    return s <= 1;
}

static void *run_job(void *arg) {
    Job *job = arg;
    Fmu *f = job->f;
    f->ok = start(f, job->k);
    if (f->ok && read_outputs(f, job->rows)) job->rows_done = 1;
    for (int i = 0; f->ok && job->rows_done == i + 1 && i < job->n_steps; i++) {
        int s;
        if (f->version == 2) {
            s = (int)f->doStep2(f->c, i * job->step, job->step, fmi2True);
        } else {
            fmi3Boolean event, terminate, early;
            fmi3Float64 last;
            s = (int)f->doStep3(f->c, i * job->step, job->step, fmi3True, &event, &terminate, &early, &last);
        }
        if (s > 1) { fprintf(stderr, "FMU %d: doStep %d returned status %d\n", job->k, i, s); break; }
        if (read_outputs(f, job->rows + (size_t)(i + 1) * f->n_out)) job->rows_done = i + 2;
    }
    if (f->c) {
        if (f->version == 2) { f->terminate2(f->c); f->free2(f->c); }
        else { f->terminate3(f->c); f->free3(f->c); }
        f->c = NULL;
    }
    return NULL;
}

static int run_threads(Fmu *fmus, int n, double step, int n_steps, int quiet) {
    static Job jobs[MAX_FMUS];
    pthread_t threads[MAX_FMUS];
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < n; k++) {
        jobs[k] = (Job){&fmus[k], k, n_steps, step, calloc((size_t)(n_steps + 1) * (fmus[k].n_out + 1), sizeof(double)), 0};
        pthread_create(&threads[k], NULL, run_job, &jobs[k]);
    }
    for (int k = 0; k < n; k++) pthread_join(threads[k], NULL);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    fprintf(stderr, "stepped %d steps in %.6f s\n", n_steps, (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    int failed = 0;
    for (int k = 0; k < n; k++) failed |= jobs[k].rows_done != n_steps + 1;
    for (int i = 0; i <= n_steps; i++) {
        if (quiet && i != 0 && i != n_steps) continue;
        int first = 1;
        for (int k = 0; k < n; k++) {
            if (jobs[k].rows_done <= i) continue;
            for (int j = 0; j < fmus[k].n_out; j++) {
                printf(first ? "%.17g" : " %.17g", jobs[k].rows[(size_t)i * fmus[k].n_out + j]);
                first = 0;
            }
        }
        printf("\n");
    }
    for (int k = 0; k < n; k++) free(jobs[k].rows);
    printf("freed\n");
    fflush(stdout);
    return failed ? 1 : 0;
}

int main(int argc, char **argv) {
    int quiet = 0, threads = 0;
    while (argc > 1 && (strcmp(argv[1], "-q") == 0 || strcmp(argv[1], "-t") == 0)) {
        if (argv[1][1] == 'q') quiet = 1; else threads = 1;
        argv++;
        argc--;
    }
    if (argc < 4 || argc - 3 > MAX_FMUS) { fprintf(stderr, "usage: fmi_host [-q] [-t] STEP N FMU [FMU ...]\n"); return 2; }
    double step = atof(argv[1]);
    int n_steps = atoi(argv[2]), n = argc - 3, failed = 0;
    static Fmu fmus[MAX_FMUS];
    for (int k = 0; k < n; k++)
        if (!parse(&fmus[k], argv[3 + k])) { fprintf(stderr, "FMU %d: bad spec\n", k); return 2; }
    if (threads) return run_threads(fmus, n, step, n_steps, quiet);
    for (int k = 0; k < n; k++) {
        fmus[k].ok = start(&fmus[k], k);
        failed |= !fmus[k].ok;
    }
    print_outputs(fmus, n, 1);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int i = 0; i < n_steps; i++) {
        for (int k = 0; k < n; k++) {
            Fmu *f = &fmus[k];
            if (!f->ok) continue;
            int s;
            if (f->version == 2) {
                s = (int)f->doStep2(f->c, i * step, step, fmi2True);
            } else {
                fmi3Boolean event, terminate, early;
                fmi3Float64 last;
                s = (int)f->doStep3(f->c, i * step, step, fmi3True, &event, &terminate, &early, &last);
            }
            if (s > 1) { fprintf(stderr, "FMU %d: doStep %d returned status %d\n", k, i, s); f->ok = 0; failed = 1; }
        }
        print_outputs(fmus, n, !quiet || i == n_steps - 1);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    fprintf(stderr, "stepped %d steps in %.6f s\n", n_steps, (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    for (int k = 0; k < n; k++) {
        Fmu *f = &fmus[k];
        if (!f->c) continue;
        if (f->version == 2) { f->terminate2(f->c); f->free2(f->c); }
        else { f->terminate3(f->c); f->free3(f->c); }
    }
    printf("freed\n"); /* every FMI call has returned */
    fflush(stdout);
    return failed ? 1 : 0;
}
