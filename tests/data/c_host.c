/* A C host for FMI 2.0 Co-Simulation FMUs, written for the tests: no Python of its own.
 * usage: c_host UNZIPPED_DIR MODEL_IDENTIFIER GUID STEP N_STEPS VALUE_REFERENCE
 * prints the Real output VALUE_REFERENCE after initialisation and after every step. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    fprintf(stderr, "[%s] %s\n", category ? category : "", message);
}

#define LOAD(type, name) type name = (type)dlsym(lib, #name); if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc != 7) { fprintf(stderr, "usage: c_host DIR MODEL GUID STEP N VR\n"); return 2; }
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2InstantiateTYPE *, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
    LOAD(fmi2DoStepTYPE *, fmi2DoStep)
    LOAD(fmi2GetRealTYPE *, fmi2GetReal)
    LOAD(fmi2TerminateTYPE *, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE *, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, argv[3], uri, &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "instantiate failed\n"); return 1; }
    double step = atof(argv[4]);
    int n = atoi(argv[5]);
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[6]);
    fmi2Real value;
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) return 1;
    if (fmi2EnterInitializationMode(c) > fmi2Warning || fmi2ExitInitializationMode(c) > fmi2Warning) return 1;
    fmi2GetReal(c, &vr, 1, &value);
    printf("%.17g\n", value);
    for (int i = 0; i < n; i++) {
        if (fmi2DoStep(c, i * step, step, fmi2True) > fmi2Warning) { fprintf(stderr, "doStep %d failed\n", i); return 1; }
        fmi2GetReal(c, &vr, 1, &value);
        printf("%.17g\n", value);
    }
    if (fmi2Terminate(c) > fmi2Warning) { fprintf(stderr, "terminate failed\n"); return 1; }
    fmi2FreeInstance(c);
    printf("freed\n");  /* every FMI call has returned */
    fflush(stdout);
    return 0;
}
