/* The native library of every FMU that `mgrs fmu build` writes: FMI 2.0 Co-Simulation when
 * compiled with -DMGRS_FMI_VERSION=2, FMI 3.0 Co-Simulation with -DMGRS_FMI_VERSION=3.
 *
 * It holds no model. Every FMI call goes to the Python object that the FMU's bundle
 * (resources/<bundle>/, see mgrs_fmu/fmi/export/runtime.py) creates at instantiation; the
 * FMI semantics (modes, step checks, messages) are written there, once for both versions.
 * What this library adds is what lets any host load the FMU with nothing set by hand:
 *
 * - It is not linked to libpython and names no Python symbol, so a host that opens it with
 *   dlopen(RTLD_NOW | RTLD_LOCAL) loads it. Python's C API is looked up at instantiation:
 *   in the process when a Python is already running there (fmpy, libcosimpy, a second
 *   FMU of ours), else in the libpython recorded at build time (resources/mgrs_python.txt),
 *   opened with RTLD_GLOBAL so that Python's own extension modules find its symbols.
 * - A self-contained FMU records its runtime relative to the resource directory
 *   (resources/python: libpython, home, the system libraries it carries): those libraries
 *   are loaded first, so that extension modules find them by soname, then its libpython.
 * - A Python it starts gets the recorded home and ignores the host's environment
 *   (PYTHONHOME, PYTHONPATH of another Python); the bundle puts the recorded site-packages
 *   first on sys.path. MGRS_FMU_LIBPYTHON and MGRS_FMU_PYTHONHOME override the record.
 * - It never finalises Python: finalising at the host's exit, from another thread, is the
 *   crash this design removes; the process's exit ends the interpreter.
 * - Every failure is logged with a category (logStatusError) before its status returns, and
 *   a failed instantiation returns NULL; nothing here aborts the host.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <spawn.h>
#include <stdint.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stddef.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

extern char **environ;

#if MGRS_FMI_VERSION == 2
#include "fmi2Functions.h"
typedef fmi2Status Status;
#define S_OK fmi2OK
#define S_WARNING fmi2Warning
#define S_ERROR fmi2Error
#define S_FATAL fmi2Fatal
#elif MGRS_FMI_VERSION == 3
#include "fmi3Functions.h"
typedef fmi3Status Status;
#define S_OK fmi3OK
#define S_WARNING fmi3Warning
#define S_ERROR fmi3Error
#define S_FATAL fmi3Fatal
#else
#error "compile with -DMGRS_FMI_VERSION=2 or 3"
#endif

/* ---- the part of Python's C API that is used, looked up at run time ---- */
typedef struct _object PyObject;
typedef long Py_ssize_t_;

static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);
    void (*SetProgramName)(const wchar_t *);
    const char *(*GetVersion)(void);
    void *(*EvalSaveThread)(void);
    int (*GILStateEnsure)(void);
    void (*GILStateRelease)(int);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*CallMethod)(PyObject *, const char *, const char *, ...);
    PyObject *(*CallMethodObjArgs)(PyObject *, PyObject *, ...);
    PyObject *(*InternFromString)(const char *);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*TupleNew)(Py_ssize_t_);
    int (*TupleSetItem)(PyObject *, Py_ssize_t_, PyObject *);
    PyObject *(*LongFromUnsignedLong)(unsigned long);
    PyObject *(*LongFromLong)(long);
    PyObject *(*FloatFromDouble)(double);
    PyObject *(*UnicodeFromString)(const char *);
    long (*LongAsLong)(PyObject *);
    double (*FloatAsDouble)(PyObject *);
    int (*ObjectIsTrue)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    Py_ssize_t_ (*ListSize)(PyObject *);
    PyObject *(*ListGetItem)(PyObject *, Py_ssize_t_);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalize)(PyObject **, PyObject **, PyObject **);
    PyObject *(*ObjectStr)(PyObject *);
    PyObject *(*SysGetObject)(const char *);
    int (*ListInsert)(PyObject *, Py_ssize_t_, PyObject *);
    int (*SequenceContains)(PyObject *, PyObject *);
    PyObject *(*BoolFromLong)(long);
    PyObject *(*BytesFromStringAndSize)(const char *, Py_ssize_t_);
    int (*BytesAsStringAndSize)(PyObject *, char **, Py_ssize_t_ *);
    int *IgnoreEnvironmentFlag;
    int *NoUserSiteDirectory;
    int *DontWriteBytecodeFlag;
    PyObject *LongType; /* &PyLong_Type, for the type check of a status */
} py;

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready = 0;    /* the API above is resolved and an interpreter runs */
static int python_started = 0;  /* this library started that interpreter */

/* ---- text helpers ---- */

/* The directory two levels above this library (binaries/<platform>/X.so → the FMU's root)
 * joined with "resources", the fallback when the host gives no usable resource location. */
static int own_resources(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)own_resources, &info) || !info.dli_fname) return 0;
    char path[4096];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(path, '/');
        if (!slash) return 0;
        *slash = '\0';
    }
    snprintf(out, size, "%s/resources", path[0] ? path : "");
    return 1;
}

static int hex(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* A resource location as hosts send it: a plain path (FMI 3.0) or a file URI in any of
 * its spellings (file:///p, file:/p, file://localhost/p; FMI 2.0), percent-decoded and
 * without a trailing slash. 0 if it is none of these. */
static int resource_path(const char *given, char *out, size_t size) {
    if (!given || !given[0]) return 0;
    const char *p = given;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//localhost/", 12) == 0) p += 11;
        else if (strncmp(p, "///", 3) == 0) p += 2;
        else if (strncmp(p, "//", 2) == 0) return 0; /* a remote host */
    } else if (strstr(p, "://")) {
        return 0;
    }
    size_t n = 0;
    for (; *p && n + 1 < size; p++) {
        if (*p == '%' && hex(p[1]) >= 0 && hex(p[2]) >= 0) {
            out[n++] = (char)(hex(p[1]) * 16 + hex(p[2]));
            p += 2;
        } else {
            out[n++] = *p;
        }
    }
    out[n] = '\0';
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
    struct stat st;
    return stat(out, &st) == 0 && S_ISDIR(st.st_mode);
}

/* The value of KEY in resources/mgrs_python.txt (lines "key=value"), or "" if absent. */
static void record_value(const char *resources, const char *key, char *out, size_t size) {
    out[0] = '\0';
    char path[4352], line[8192];
    snprintf(path, sizeof path, "%s/mgrs_python.txt", resources);
    FILE *f = fopen(path, "r");
    if (!f) return;
    size_t klen = strlen(key);
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, key, klen) == 0 && line[klen] == '=') {
            char *v = line + klen + 1;
            v[strcspn(v, "\r\n")] = '\0';
            snprintf(out, size, "%s", v);
            break;
        }
    }
    fclose(f);
}

/* ---- the host's logger, the same for both versions ---- */

/* The value references of recent gets and sets as Python tuples: a master asks for the same
 * lists at every step, and the bundle keeps what it made for a tuple it has seen. */
#define REF_SLOTS 6
typedef struct {
    size_t n;
    unsigned int *vr;
    PyObject *tuple;
} RefSlot;

typedef struct {
    pid_t pid;               /* the child process serving an instance out of process, 0 if none */
    int fd;                  /* its end of the socket pair */
    unsigned char *strings;  /* the reply whose texts the last string get handed out */
} Child;

typedef struct {
    PyObject *obj;           /* the bundle's Instance */
    Child child;             /* or the child process that holds it */
    PyObject *strings;       /* keeps the text of the last string get alive */
    RefSlot refs[REF_SLOTS];
    int next_slot;
    char name[256];
#if MGRS_FMI_VERSION == 2
    fmi2CallbackFunctions callbacks;
#else
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
#endif
} Instance;

static void host_log(Instance *c, Status status, const char *category, const char *message) {
#if MGRS_FMI_VERSION == 2
    /* The FMI 2.0 logger takes a printf format. The text goes as the format with each % doubled
     * and no arguments: a host that formats prints the text, and one that cannot format
     * variadic arguments (a ctypes callback) still receives it, with %% for %. */
    char format[16384];
    size_t n = 0;
    for (const char *p = message; *p && n + 2 < sizeof format; p++) {
        if (*p == '%') format[n++] = '%';
        format[n++] = *p;
    }
    format[n] = '\0';
    if (c->callbacks.logger)
        c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status, category, format);
#else
    if (c->log_message) c->log_message(c->environment, status, category, message);
#endif
}

static void log_error(Instance *c, const char *fmt, ...) {
    char text[8192];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    host_log(c, S_ERROR, "logStatusError", text);
}

/* ---- starting or joining Python ---- */

#define RESOLVE(field, name)                                                   \
    do {                                                                       \
        *(void **)(&py.field) = dlsym(lib, name);                              \
        if (!py.field) { snprintf(why, size, "%s has no %s", where, name); return 0; } \
    } while (0)

static int resolve_api(void *lib, const char *where, char *why, size_t size) {
    RESOLVE(IsInitialized, "Py_IsInitialized");
    RESOLVE(InitializeEx, "Py_InitializeEx");
    RESOLVE(GetVersion, "Py_GetVersion");
    RESOLVE(EvalSaveThread, "PyEval_SaveThread");
    RESOLVE(GILStateEnsure, "PyGILState_Ensure");
    RESOLVE(GILStateRelease, "PyGILState_Release");
    RESOLVE(ImportModule, "PyImport_ImportModule");
    RESOLVE(GetAttrString, "PyObject_GetAttrString");
    RESOLVE(CallMethod, "PyObject_CallMethod");
    RESOLVE(CallMethodObjArgs, "PyObject_CallMethodObjArgs");
    RESOLVE(InternFromString, "PyUnicode_InternFromString");
    RESOLVE(IncRef, "Py_IncRef");
    RESOLVE(DecRef, "Py_DecRef");
    RESOLVE(TupleNew, "PyTuple_New");
    RESOLVE(TupleSetItem, "PyTuple_SetItem");
    RESOLVE(LongFromUnsignedLong, "PyLong_FromUnsignedLong");
    RESOLVE(LongFromLong, "PyLong_FromLong");
    RESOLVE(FloatFromDouble, "PyFloat_FromDouble");
    RESOLVE(UnicodeFromString, "PyUnicode_FromString");
    RESOLVE(LongAsLong, "PyLong_AsLong");
    RESOLVE(FloatAsDouble, "PyFloat_AsDouble");
    RESOLVE(ObjectIsTrue, "PyObject_IsTrue");
    RESOLVE(UnicodeAsUTF8, "PyUnicode_AsUTF8");
    RESOLVE(ListSize, "PyList_Size");
    RESOLVE(ListGetItem, "PyList_GetItem");
    RESOLVE(ErrOccurred, "PyErr_Occurred");
    RESOLVE(ErrFetch, "PyErr_Fetch");
    RESOLVE(ErrNormalize, "PyErr_NormalizeException");
    RESOLVE(ObjectStr, "PyObject_Str");
    RESOLVE(SysGetObject, "PySys_GetObject");
    RESOLVE(ListInsert, "PyList_Insert");
    RESOLVE(SequenceContains, "PySequence_Contains");
    RESOLVE(BoolFromLong, "PyBool_FromLong");
    RESOLVE(BytesFromStringAndSize, "PyBytes_FromStringAndSize");
    RESOLVE(BytesAsStringAndSize, "PyBytes_AsStringAndSize");
    RESOLVE(LongType, "PyLong_Type");
    /* optional: deprecated configuration of an interpreter this library starts */
    *(void **)(&py.SetPythonHome) = dlsym(lib, "Py_SetPythonHome");
    *(void **)(&py.SetProgramName) = dlsym(lib, "Py_SetProgramName");
    py.IgnoreEnvironmentFlag = (int *)dlsym(lib, "Py_IgnoreEnvironmentFlag");
    py.NoUserSiteDirectory = (int *)dlsym(lib, "Py_NoUserSiteDirectory");
    py.DontWriteBytecodeFlag = (int *)dlsym(lib, "Py_DontWriteBytecodeFlag");
    return 1;
}

/* "3.11" from "3.11.7 (main, ...)": the ABI that the bundle's compiled packages need. */
static void major_minor(const char *version, char *out, size_t size) {
    int major = 0, minor = 0;
    sscanf(version, "%d.%d", &major, &minor);
    snprintf(out, size, "%d.%d", major, minor);
}

/* A recorded path as an absolute one: a relative path (a self-contained FMU's runtime) is
 * under the resource directory. */
static void recorded_path(const char *resources, const char *key, char *out, size_t size) {
    char value[4096];
    record_value(resources, key, value, sizeof value);
    if (value[0] && value[0] != '/') snprintf(out, size, "%s/%s", resources, value);
    else snprintf(out, size, "%s", value);
}

/* A self-contained FMU carries the system libraries its runtime links beyond glibc and the
 * GCC runtime (resources/mgrs_python.txt: preload=a:b:..., dependencies first). Loaded here,
 * before any extension module that needs them, the loader finds them by soname. */
static int preload_libraries(const char *resources, char *why, size_t size) {
    char list[8192];
    record_value(resources, "preload", list, sizeof list);
    for (char *item = strtok(list, ":"); item; item = strtok(NULL, ":")) {
        char path[8192];
        snprintf(path, sizeof path, "%s/%s", resources, item);
        if (!dlopen(path, RTLD_NOW | RTLD_LOCAL)) {
            snprintf(why, size, "a library this FMU carries cannot be loaded (%s): %s", path, dlerror());
            return 0;
        }
    }
    return 1;
}

/* A lock for the whole process, shared by every copy of this library (each FMU, each unzipped
 * directory has its own copy, with its own statics): an abstract Unix socket name that one
 * holder at a time can bind; it is gone when the holder closes it, or exits. Starting or
 * joining Python happens under it, so that two FMUs instantiated in two threads at once do
 * not both start an interpreter. -1 if no socket can be had (then only this copy's mutex). */
static int process_lock(void) {
    struct sockaddr_un address = {.sun_family = AF_UNIX};
    int n = snprintf(address.sun_path + 1, sizeof address.sun_path - 1, "mgrs-fmu-python-%ld", (long)getpid());
    socklen_t length = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + 1 + (size_t)n);
    for (int tries = 0; tries < 600000; tries++) { /* 10 minutes */
        int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (fd < 0) return -1;
        if (bind(fd, (struct sockaddr *)&address, length) == 0) return fd;
        int error = errno;
        close(fd);
        if (error != EADDRINUSE) return -1;
        struct timespec wait = {0, 1000000};
        nanosleep(&wait, NULL);
    }
    return -1;
}

static int start_python(const char *resources, char *why, size_t size, int *foreign) {
    char libpython[4096], home[4096], executable[4096], version[64], want[16], have[16], runtime[64];
    const char *env_lib = getenv("MGRS_FMU_LIBPYTHON"), *env_home = getenv("MGRS_FMU_PYTHONHOME");
    record_value(resources, "runtime", runtime, sizeof runtime);
    recorded_path(resources, "libpython", libpython, sizeof libpython);
    recorded_path(resources, "home", home, sizeof home);
    recorded_path(resources, "executable", executable, sizeof executable);
    record_value(resources, "version", version, sizeof version);
    if (strcmp(runtime, "self-contained") != 0) { /* a linked FMU may be pointed at another Python */
        if (env_lib && env_lib[0]) snprintf(libpython, sizeof libpython, "%s", env_lib);
        if (env_home && env_home[0]) snprintf(home, sizeof home, "%s", env_home);
    }
    if (!preload_libraries(resources, why, size)) return 0;
    if (!version[0]) {
        snprintf(why, size, "%s/mgrs_python.txt is missing or has no version: the FMU is incomplete; "
                 "rebuild it with mgrs fmu build", resources);
        return 0;
    }
    major_minor(version, want, sizeof want);

    void *lib = RTLD_DEFAULT;
    const char *where = "this process";
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        /* No Python in the process's global scope: open the recorded one. A libpython that
         * another library loaded privately is the same object and becomes global here. */
        lib = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            snprintf(why, size, "the Python this FMU was built with (%s) cannot be loaded: %s; rebuild the FMU "
                     "with `mgrs fmu build` where it is to run, or set MGRS_FMU_LIBPYTHON to the libpython%s of "
                     "a Python %s with the project's packages (and MGRS_FMU_PYTHONHOME to its prefix)",
                     libpython, dlerror(), want, want);
            return 0;
        }
        where = libpython;
    }
    if (!resolve_api(lib, where, why, size)) return 0;
    major_minor(py.GetVersion(), have, sizeof have);
    if (strcmp(have, want) != 0) {
        snprintf(why, size, "%s runs Python %s, this FMU was built for Python %s", where, have, want);
        *foreign = 1; /* served out of process, by the FMU's own Python */
        return 0;
    }
    if (!py.IsInitialized()) {
        /* Starting Python with a wrong home would end the process (Fatal Python error):
         * check first that the home holds this version's standard library. */
        char probe[4352];
        struct stat st;
        snprintf(probe, sizeof probe, "%s/lib/python%s/encodings/__init__.py", home, want);
        if (stat(probe, &st) != 0) snprintf(probe, sizeof probe, "%s/lib/python%s/encodings/__init__.pyc", home, want);
        if (stat(probe, &st) != 0) {
            snprintf(why, size, "the standard library of Python %s is not under %s (no %s): rebuild the FMU "
                     "with `mgrs fmu build` where it is to run, or set MGRS_FMU_PYTHONHOME to the prefix of "
                     "the Python of MGRS_FMU_LIBPYTHON", want, home, probe);
            return 0;
        }
        static wchar_t whome[4096], wexe[4096];
        if (mbstowcs(whome, home, 4095) == (size_t)-1 || (executable[0] && mbstowcs(wexe, executable, 4095) == (size_t)-1)) {
            snprintf(why, size, "the recorded Python paths are not valid text in this locale: %s, %s", home, executable);
            return 0;
        }
        if (py.IgnoreEnvironmentFlag) *py.IgnoreEnvironmentFlag = 1;
        if (py.NoUserSiteDirectory) *py.NoUserSiteDirectory = 1;
        if (py.DontWriteBytecodeFlag) *py.DontWriteBytecodeFlag = 1;
        if (py.SetPythonHome) py.SetPythonHome(whome);
        if (py.SetProgramName && executable[0]) py.SetProgramName(wexe);
        py.InitializeEx(0); /* 0: Python installs no signal handlers in the host */
        py.EvalSaveThread(); /* every call below takes the GIL for itself, from any thread */
        python_started = 1;
    }
    python_ready = 1;
    return 1;
}

/* Drop a pending Python exception (one raised while a failure was being reported). */
static void clear_error(void) {
    if (!py.ErrOccurred()) return;
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.ErrFetch(&type, &value, &tb);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
}

/* The pending Python exception as "Type: text" (cleared). */
static void exception_text(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.ErrFetch(&type, &value, &tb);
    py.ErrNormalize(&type, &value, &tb);
    const char *tname = "exception", *text = "";
    PyObject *name = type ? py.GetAttrString(type, "__name__") : NULL;
    PyObject *str = value ? py.ObjectStr(value) : NULL;
    if (name) tname = py.UnicodeAsUTF8(name);
    if (str) text = py.UnicodeAsUTF8(str);
    clear_error();
    snprintf(out, size, "%s: %s", tname ? tname : "exception", text ? text : "");
    if (name) py.DecRef(name);
    if (str) py.DecRef(str);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (tb) py.DecRef(tb);
}

/* Hand the instance's pending messages to the host (Instance.take_log() → [(status, category, text)]). */
static void drain_log(Instance *c) {
    PyObject *items = py.CallMethod(c->obj, "take_log", NULL);
    if (!items) {
        char text[4096];
        exception_text(text, sizeof text);
        log_error(c, "messages lost: %s", text);
        return;
    }
    Py_ssize_t_ n = py.ListSize(items);
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *item = py.ListGetItem(items, i);
        PyObject *s = py.CallMethod(item, "__getitem__", "i", 0);
        PyObject *cat = py.CallMethod(item, "__getitem__", "i", 1);
        PyObject *msg = py.CallMethod(item, "__getitem__", "i", 2);
        if (s && cat && msg) host_log(c, (Status)py.LongAsLong(s), py.UnicodeAsUTF8(cat), py.UnicodeAsUTF8(msg));
        if (s) py.DecRef(s);
        if (cat) py.DecRef(cat);
        if (msg) py.DecRef(msg);
    }
    py.DecRef(items);
    clear_error();
}

/* A method's result as a status: an int status (bit 8 set: messages are waiting), or a
 * raised exception (logged; fmiError). Consumes the reference. */
#define LOG_PENDING 0x100
static Status to_status(Instance *c, PyObject *result, const char *call) {
    if (!result) {
        char text[4096];
        exception_text(text, sizeof text);
        log_error(c, "%s failed: %s", call, text);
        return S_ERROR;
    }
    long value = py.LongAsLong(result);
    py.DecRef(result);
    if (value == -1 && py.ErrOccurred()) {
        char text[4096];
        exception_text(text, sizeof text);
        log_error(c, "%s returned no status: %s", call, text);
        return S_ERROR;
    }
    if (value & LOG_PENDING) drain_log(c);
    value &= 0xff;
    return value > S_FATAL ? S_ERROR : (Status)value;
}

/* A new reference to the tuple of value references vr[0..n) (the GIL held). */
static PyObject *references(Instance *c, const unsigned int *vr, size_t n) {
    for (int k = 0; k < REF_SLOTS; k++) {
        RefSlot *slot = &c->refs[k];
        if (slot->tuple && slot->n == n && memcmp(slot->vr, vr, n * sizeof *vr) == 0) {
            py.IncRef(slot->tuple);
            return slot->tuple;
        }
    }
    PyObject *t = py.TupleNew((Py_ssize_t_)n);
    for (size_t i = 0; t && i < n; i++) py.TupleSetItem(t, (Py_ssize_t_)i, py.LongFromUnsignedLong(vr[i]));
    unsigned int *copy = t ? malloc(n * sizeof *vr) : NULL;
    if (copy) {
        RefSlot *slot = &c->refs[c->next_slot];
        c->next_slot = (c->next_slot + 1) % REF_SLOTS;
        if (slot->tuple) py.DecRef(slot->tuple);
        free(slot->vr);
        memcpy(copy, vr, n * sizeof *vr);
        slot->n = n;
        slot->vr = copy;
        slot->tuple = t;
        py.IncRef(t);
    }
    return t;
}

/* Interned method names, made once (the GIL held). */
enum { M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_GET_STRING, M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN,
       M_SET_STRING, M_DO_STEP, M_COUNT };
static const char *method_names[M_COUNT] = {"get_real", "get_integer", "get_boolean", "get_string", "set_real",
                                            "set_integer", "set_boolean", "set_string", "do_step"};
static PyObject *method_objects[M_COUNT];

static PyObject *method(int m) {
    if (!method_objects[m]) method_objects[m] = py.InternFromString(method_names[m]);
    return method_objects[m];
}

/* obj.<m>(a, b): consumes a and b. */
static PyObject *call2(Instance *c, int m, PyObject *a, PyObject *b) {
    PyObject *result = a && (b || m < M_SET_REAL) ? py.CallMethodObjArgs(c->obj, method(m), a, b, NULL) : NULL;
    if (a) py.DecRef(a);
    if (b) py.DecRef(b);
    return result;
}

/* The result of a get: a list of n values on success, an int status otherwise. */
static int is_list_of(Instance *c, PyObject *result, size_t n, Status *status, const char *call) {
    if (!result) { *status = to_status(c, NULL, call); return 0; }
    PyObject *type = py.GetAttrString(result, "__class__");
    int is_int = type == py.LongType;
    if (type) py.DecRef(type);
    if (is_int) { *status = to_status(c, result, call); return 0; }
    if (py.ListSize(result) != (Py_ssize_t_)n) {
        clear_error();
        log_error(c, "%s gave a wrong number of values", call);
        py.DecRef(result);
        *status = S_ERROR;
        return 0;
    }
    return 1;
}

/* ================== out of process: the FMU's own Python in a child ==================
 *
 * Where the process runs a Python that cannot serve the FMU (another version, or other
 * builds of the packages the FMU carries) or MGRS_FMU_OUT_OF_PROCESS=1 is set, an instance
 * is served by a child process: the FMU's interpreter (resources/python/bin for a
 * self-contained FMU, the build's for a linked one) running the bundle's child module
 * (resources/<bundle>/child.py). Each FMI call is one request and one reply over a socket
 * pair (MSG_NOSIGNAL: a child that died is an Error, never a SIGPIPE in the host). A frame
 * is a 4-byte length and items, each a tag and its data: i int64, d double, s text, y bytes,
 * U uint32 array, D double array, I int64 array, S text array (lengths as uint32, texts
 * NUL-terminated). A reply is: i status, i number of messages, each (i status, s category,
 * s text), then the call's values. The child exits when its socket closes. */

typedef struct { unsigned char *data; size_t n, cap; } Buf;
typedef struct { const unsigned char *p, *end; } Rd;

static int buf_put(Buf *b, const void *src, size_t n) {
    if (b->n + n > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (cap < b->n + n) cap *= 2;
        unsigned char *grown = realloc(b->data, cap);
        if (!grown) return 0;
        b->data = grown;
        b->cap = cap;
    }
    memcpy(b->data + b->n, src, n);
    b->n += n;
    return 1;
}
static void put_tag(Buf *b, char tag) { buf_put(b, &tag, 1); }
static void put_u32(Buf *b, uint32_t v) { buf_put(b, &v, 4); }
static void put_i(Buf *b, long long v) { int64_t x = v; put_tag(b, 'i'); buf_put(b, &x, 8); }
static void put_d(Buf *b, double v) { put_tag(b, 'd'); buf_put(b, &v, 8); }
static void put_text(Buf *b, const char *text) { size_t n = strlen(text); put_u32(b, (uint32_t)n); buf_put(b, text, n); }
static void put_s(Buf *b, const char *text) { put_tag(b, 's'); put_text(b, text ? text : ""); }
static void put_y(Buf *b, const void *data, size_t n) { put_tag(b, 'y'); put_u32(b, (uint32_t)n); buf_put(b, data, n); }
static void put_U(Buf *b, const unsigned int *vr, size_t n) {
    put_tag(b, 'U'); put_u32(b, (uint32_t)n);
    for (size_t i = 0; i < n; i++) { uint32_t v = vr[i]; buf_put(b, &v, 4); }
}
static void put_D(Buf *b, const double *v, size_t n) { put_tag(b, 'D'); put_u32(b, (uint32_t)n); buf_put(b, v, 8 * n); }
static void put_I(Buf *b, const void *v, size_t n, int width) { /* width 4: int, 1: bool byte */
    put_tag(b, 'I'); put_u32(b, (uint32_t)n);
    for (size_t i = 0; i < n; i++) {
        int64_t x = width == 1 ? ((const unsigned char *)v)[i] : ((const int *)v)[i];
        buf_put(b, &x, 8);
    }
}
static void put_S(Buf *b, const char *const *v, size_t n) {
    put_tag(b, 'S'); put_u32(b, (uint32_t)n);
    for (size_t i = 0; i < n; i++) put_text(b, v[i] ? v[i] : "");
}

static int rd_tag(Rd *r, char tag) { if (r->p >= r->end || *r->p != tag) return 0; r->p++; return 1; }
static int rd_u32(Rd *r, uint32_t *v) { if (r->end - r->p < 4) return 0; memcpy(v, r->p, 4); r->p += 4; return 1; }
static int rd_i(Rd *r, long long *v) {
    int64_t x;
    if (!rd_tag(r, 'i') || r->end - r->p < 8) return 0;
    memcpy(&x, r->p, 8); r->p += 8; *v = x; return 1;
}
static int rd_text(Rd *r, const char **text) { /* NUL-terminated in the frame */
    uint32_t n;
    if (!rd_u32(r, &n) || (size_t)(r->end - r->p) < (size_t)n + 1) return 0;
    *text = (const char *)r->p; r->p += n + 1; return 1;
}
static int rd_s(Rd *r, const char **text) { return rd_tag(r, 's') && rd_text(r, text); }
static int rd_array(Rd *r, char tag, size_t want, size_t width, void *out) {
    uint32_t n;
    if (!rd_tag(r, tag) || !rd_u32(r, &n) || n != want || (size_t)(r->end - r->p) < width * n) return 0;
    memcpy(out, r->p, width * n); r->p += width * n; return 1;
}

static int send_all(int fd, const void *data, size_t n) {
    const unsigned char *p = data;
    while (n) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return 0;
        p += k; n -= (size_t)k;
    }
    return 1;
}
static int recv_all(int fd, void *data, size_t n) {
    unsigned char *p = data;
    while (n) {
        ssize_t k = recv(fd, p, n, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return 0;
        p += k; n -= (size_t)k;
    }
    return 1;
}

/* Send the request in `req` (freed here) and read the reply into *frame (the caller frees
 * it); the status, with the messages handed to the host's logger; *r is left at the values. */
static Status remote(Instance *c, Buf *req, unsigned char **frame, Rd *r, const char *call) {
    *frame = NULL;
    uint32_t n = (uint32_t)req->n, size;
    int sent = send_all(c->child.fd, &n, 4) && send_all(c->child.fd, req->data, req->n);
    free(req->data);
    req->data = NULL;
    if (!sent || !recv_all(c->child.fd, &size, 4) || !(*frame = malloc(size ? size : 1))
        || !recv_all(c->child.fd, *frame, size)) {
        int status = 0;
        pid_t done = waitpid(c->child.pid, &status, WNOHANG);
        log_error(c, "%s failed: the child process serving this FMU (pid %d) %s", call, (int)c->child.pid,
                  done == c->child.pid ? (WIFSIGNALED(status) ? "was killed by a signal" : "ended")
                                       : "does not answer");
        free(*frame);
        *frame = NULL;
        return S_ERROR;
    }
    r->p = *frame;
    r->end = *frame + size;
    long long status, count;
    if (!rd_i(r, &status) || !rd_i(r, &count)) {
        log_error(c, "%s failed: the child process sent a reply that cannot be read", call);
        return S_ERROR;
    }
    for (long long k = 0; k < count; k++) {
        long long level;
        const char *category, *text;
        if (!rd_i(r, &level) || !rd_s(r, &category) || !rd_s(r, &text)) break;
        host_log(c, (Status)level, category, text);
    }
    return status > S_FATAL || status < 0 ? S_ERROR : (Status)status;
}

static Status remote_simple(Instance *c, Buf *req, const char *call) {
    unsigned char *frame;
    Rd r;
    Status status = remote(c, req, &frame, &r, call);
    free(frame);
    return status;
}

static Buf request(const char *op) { Buf b = {0}; put_s(&b, op); return b; }

/* Start the child for instance `c`; 1 on success, 0 with the reason in why. */
static int spawn_child(Instance *c, const char *resources, char *why, size_t size) {
    char exe[4096], bundle[256], runtime[64], library_path[8192], code[512];
    recorded_path(resources, "executable", exe, sizeof exe);
    record_value(resources, "bundle", bundle, sizeof bundle);
    record_value(resources, "runtime", runtime, sizeof runtime);
    struct stat st;
    if (!exe[0] || stat(exe, &st) != 0) {
        snprintf(why, size, "no Python to serve it out of process: the FMU's interpreter %s is not there%s",
                 exe[0] ? exe : "(none recorded)",
                 strcmp(runtime, "self-contained") ? " (a linked FMU: rebuild it self-contained with mgrs fmu build)" : "");
        return 0;
    }
    if (access(exe, X_OK) != 0) chmod(exe, st.st_mode | 0111); /* unzipping may drop the mode */
    int pair[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, pair) != 0) {
        snprintf(why, size, "no socket pair for the child process: %s", strerror(errno));
        return 0;
    }
    int high = fcntl(pair[1], F_DUPFD_CLOEXEC, 10); /* clear of 3, which the child gets */
    close(pair[1]);
    snprintf(code, sizeof code, "import sys; sys.path.insert(0, sys.argv[1]); "
             "__import__(sys.argv[2] + '.child', fromlist=['serve']).serve(3, sys.argv[1])");
    char *argv[] = {exe, "-I", "-c", code, (char *)resources, bundle, NULL};
    /* the host's environment, with the FMU's own libraries first on the library path */
    size_t count = 0;
    while (environ[count]) count++;
    char **env = calloc(count + 2, sizeof *env);
    if (!env || high < 0) {
        snprintf(why, size, "no memory or descriptor for the child process");
        free(env); close(pair[0]); if (high >= 0) close(high);
        return 0;
    }
    const char *old = getenv("LD_LIBRARY_PATH");
    int own_libraries = strcmp(runtime, "self-contained") == 0;
    snprintf(library_path, sizeof library_path, "LD_LIBRARY_PATH=%s/python/lib%s%s", resources,
             old && old[0] ? ":" : "", old ? old : "");
    size_t k = 0;
    for (size_t i = 0; i < count; i++)
        if (!own_libraries || strncmp(environ[i], "LD_LIBRARY_PATH=", 16) != 0) env[k++] = environ[i];
    if (own_libraries) env[k++] = library_path;
    env[k] = NULL;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, high, 3);
    pid_t pid;
    int failed = posix_spawn(&pid, exe, &actions, NULL, argv, env);
    posix_spawn_file_actions_destroy(&actions);
    free(env);
    close(high);
    if (failed) {
        close(pair[0]);
        snprintf(why, size, "the child process %s could not be started: %s", exe, strerror(failed));
        return 0;
    }
    c->child.pid = pid;
    c->child.fd = pair[0];
    return 1;
}

static Instance *remote_instantiate(Instance *c, const char *token, const char *resources, int fmi_version,
                                    int logging_on, const char *reason) {
    char why[8192];
    if (!spawn_child(c, resources, why, sizeof why)) {
        log_error(c, "instantiation failed: the Python in this process cannot serve this FMU (%s), and %s", reason, why);
        return NULL;
    }
    Buf req = request("instantiate");
    put_s(&req, c->name);
    put_s(&req, token ? token : "");
    put_i(&req, fmi_version);
    put_i(&req, logging_on);
    put_s(&req, reason);
    if (remote_simple(c, &req, "instantiation") > S_WARNING) {
        close(c->child.fd); /* the child reads the end of its socket and exits */
        int status;
        waitpid(c->child.pid, &status, 0);
        c->child.pid = 0;
        return NULL;
    }
    return c;
}

static void remote_free(Instance *c) {
    Buf req = request("free");
    remote_simple(c, &req, "free");
    close(c->child.fd);
    int status;
    waitpid(c->child.pid, &status, 0);
    free(c->child.strings);
}

static Status remote_call(Instance *c, const char *method, int kind, double a, double b, int i) {
    Buf req = request("call");
    put_s(&req, method);
    if (kind == 1) { put_d(&req, a); put_d(&req, b); }
    else if (kind == 2) put_i(&req, i);
    return remote_simple(c, &req, method);
}

static Status remote_get(Instance *c, const char *op, const unsigned int *vr, size_t n, char tag, void *out,
                         int width, const char *call) {
    Buf req = request(op);
    put_U(&req, vr, n);
    unsigned char *frame;
    Rd r;
    Status status = remote(c, &req, &frame, &r, call);
    if (status <= S_WARNING && frame) {
        int ok;
        if (tag == 'D') {
            ok = rd_array(&r, 'D', n, 8, out);
        } else if (tag == 'I') {
            int64_t *tmp = malloc(8 * (n ? n : 1));
            ok = tmp && rd_array(&r, 'I', n, 8, tmp);
            for (size_t i = 0; ok && i < n; i++) {
                if (width == 1) ((unsigned char *)out)[i] = (unsigned char)(tmp[i] != 0);
                else ((int *)out)[i] = (int)tmp[i];
            }
            free(tmp);
        } else { /* S: texts that live in the frame until the next string get */
            uint32_t m;
            ok = rd_tag(&r, 'S') && rd_u32(&r, &m) && m == n;
            for (size_t i = 0; ok && i < n; i++) ok = rd_text(&r, &((const char **)out)[i]);
            if (ok) { free(c->child.strings); c->child.strings = frame; frame = NULL; }
        }
        if (!ok) { log_error(c, "%s failed: the child process sent values that cannot be read", call); status = S_ERROR; }
    }
    free(frame);
    return status;
}

static Status remote_set(Instance *c, const char *op, const unsigned int *vr, size_t n, char tag, const void *values,
                         int width) {
    Buf req = request(op);
    put_U(&req, vr, n);
    if (tag == 'D') put_D(&req, values, n);
    else if (tag == 'I') put_I(&req, values, n, width);
    else put_S(&req, values, n);
    return remote_simple(c, &req, op);
}

/* states out of process are numbers the child keeps its states under (from 1) */
static Status remote_state_op(Instance *c, const char *op, long long id, long long *out_id) {
    Buf req = request(op);
    if (id) put_i(&req, id);
    unsigned char *frame;
    Rd r;
    Status status = remote(c, &req, &frame, &r, op);
    if (out_id && status <= S_WARNING && frame && !rd_i(&r, out_id)) {
        log_error(c, "%s failed: the child process sent no state", op);
        status = S_ERROR;
    }
    free(frame);
    return status;
}

static Status remote_serialize(Instance *c, long long id, unsigned char *out, size_t size, size_t *needed) {
    Buf req = request("serialize_state");
    put_i(&req, id);
    unsigned char *frame;
    Rd r;
    Status status = remote(c, &req, &frame, &r, "SerializeFMUState");
    uint32_t n = 0;
    if (status <= S_WARNING && frame) {
        if (!rd_tag(&r, 'y') || !rd_u32(&r, &n) || (size_t)(r.end - r.p) < n) {
            log_error(c, "SerializeFMUState failed: the child process sent no bytes");
            status = S_ERROR;
        } else if (needed) {
            *needed = n;
        } else if (n > size) {
            log_error(c, "SerializeFMUState: the buffer holds %zu bytes, the state needs %zu (ask "
                      "SerializedFMUStateSize first)", size, (size_t)n);
            status = S_ERROR;
        } else {
            memcpy(out, r.p, n);
        }
    }
    free(frame);
    return status;
}

static Status remote_deserialize(Instance *c, const unsigned char *data, size_t size, long long *id) {
    Buf req = request("deserialize_state");
    put_y(&req, data, size);
    unsigned char *frame;
    Rd r;
    Status status = remote(c, &req, &frame, &r, "DeserializeFMUState");
    if (status <= S_WARNING && frame && !rd_i(&r, id)) {
        log_error(c, "DeserializeFMUState failed: the child process sent no state");
        status = S_ERROR;
    }
    free(frame);
    return status;
}

#define GIL_BEGIN int gil_ = py.GILStateEnsure()
#define GIL_END py.GILStateRelease(gil_)
#define CHECK_INSTANCE(c)                                      \
    if (!(c) || !(c)->obj) return S_ERROR
#define CHECK_VR(vr, n) \
    if ((n) > 0 && !(vr)) { log_error(c, "no value references given"); return S_ERROR; }

static Status get_reals(Instance *c, const unsigned int *vr, size_t n, double *value, const char *call) {
    if (c && c->child.pid) return remote_get(c, "get_real", vr, n, 'D', value, 8, call);
    CHECK_INSTANCE(c);
    CHECK_VR(vr, n);
    if (n == 0) return S_OK;
    Status status = S_OK;
    GIL_BEGIN;
    PyObject *result = call2(c, M_GET_REAL, references(c, vr, n), NULL);
    if (is_list_of(c, result, n, &status, call)) {
        for (size_t i = 0; i < n; i++) value[i] = py.FloatAsDouble(py.ListGetItem(result, (Py_ssize_t_)i));
        py.DecRef(result);
    }
    GIL_END;
    return status;
}

static Status get_integers(Instance *c, const unsigned int *vr, size_t n, int *value, const char *call) {
    if (c && c->child.pid) return remote_get(c, "get_integer", vr, n, 'I', value, 4, call);
    CHECK_INSTANCE(c);
    CHECK_VR(vr, n);
    if (n == 0) return S_OK;
    Status status = S_OK;
    GIL_BEGIN;
    PyObject *result = call2(c, M_GET_INTEGER, references(c, vr, n), NULL);
    if (is_list_of(c, result, n, &status, call)) {
        for (size_t i = 0; i < n; i++) value[i] = (int)py.LongAsLong(py.ListGetItem(result, (Py_ssize_t_)i));
        py.DecRef(result);
    }
    GIL_END;
    return status;
}

/* booleans as ints (FMI 2.0 fmi2Boolean) or as bytes (FMI 3.0 bool): width 4 or 1 */
static Status get_booleans(Instance *c, const unsigned int *vr, size_t n, void *value, int width, const char *call) {
    if (c && c->child.pid) return remote_get(c, "get_boolean", vr, n, 'I', value, width, call);
    CHECK_INSTANCE(c);
    CHECK_VR(vr, n);
    if (n == 0) return S_OK;
    Status status = S_OK;
    GIL_BEGIN;
    PyObject *result = call2(c, M_GET_BOOLEAN, references(c, vr, n), NULL);
    if (is_list_of(c, result, n, &status, call)) {
        for (size_t i = 0; i < n; i++) {
            int b = py.ObjectIsTrue(py.ListGetItem(result, (Py_ssize_t_)i)) == 1;
            if (width == 1) ((unsigned char *)value)[i] = (unsigned char)b;
            else ((int *)value)[i] = b;
        }
        py.DecRef(result);
    }
    GIL_END;
    return status;
}

static Status get_strings(Instance *c, const unsigned int *vr, size_t n, const char **value, const char *call) {
    if (c && c->child.pid) return remote_get(c, "get_string", vr, n, 'S', value, 0, call);
    CHECK_INSTANCE(c);
    CHECK_VR(vr, n);
    if (n == 0) return S_OK;
    Status status = S_OK;
    GIL_BEGIN;
    PyObject *result = call2(c, M_GET_STRING, references(c, vr, n), NULL);
    if (is_list_of(c, result, n, &status, call)) {
        for (size_t i = 0; i < n; i++) value[i] = py.UnicodeAsUTF8(py.ListGetItem(result, (Py_ssize_t_)i));
        if (c->strings) py.DecRef(c->strings);
        c->strings = result; /* the texts live until the next string get */
    }
    GIL_END;
    return status;
}

/* Sets: the values go as a tuple of Python objects made by MAKE(i). */
#define SET_BODY(m, MAKE)                                                            \
    CHECK_INSTANCE(c);                                                               \
    CHECK_VR(vr, n);                                                                 \
    if (n == 0) return S_OK;                                                         \
    GIL_BEGIN;                                                                       \
    PyObject *values = py.TupleNew((Py_ssize_t_)n);                                  \
    for (size_t i = 0; values && i < n; i++) py.TupleSetItem(values, (Py_ssize_t_)i, MAKE); \
    Status status = to_status(c, call2(c, m, references(c, vr, n), values), method_names[m]); \
    GIL_END;                                                                         \
    return status

static Status set_reals(Instance *c, const unsigned int *vr, size_t n, const double *value) {
    if (c && c->child.pid) return remote_set(c, "set_real", vr, n, 'D', value, 8);
    SET_BODY(M_SET_REAL, py.FloatFromDouble(value[i]));
}
static Status set_integers(Instance *c, const unsigned int *vr, size_t n, const int *value) {
    if (c && c->child.pid) return remote_set(c, "set_integer", vr, n, 'I', value, 4);
    SET_BODY(M_SET_INTEGER, py.LongFromLong(value[i]));
}
static Status set_booleans(Instance *c, const unsigned int *vr, size_t n, const void *value, int width) {
    if (c && c->child.pid) return remote_set(c, "set_boolean", vr, n, 'I', value, width);
    SET_BODY(M_SET_BOOLEAN, py.BoolFromLong(width == 1 ? ((const unsigned char *)value)[i] : ((const int *)value)[i]));
}
static Status set_strings(Instance *c, const unsigned int *vr, size_t n, const char *const *value) {
    if (c && c->child.pid) return remote_set(c, "set_string", vr, n, 'S', value, 0);
    SET_BODY(M_SET_STRING, py.UnicodeFromString(value[i] ? value[i] : ""));
}

/* Instantiation, the same for both versions: NULL after a logged reason on any failure. */
static Instance *instantiate(const char *name, const char *token, const char *location, int fmi_version,
                             int logging_on, Instance *c) {
    char resources[4096], why[8192], bundle[256];
    snprintf(c->name, sizeof c->name, "%s", name ? name : "");
    if (!resource_path(location, resources, sizeof resources) && !own_resources(resources, sizeof resources)) {
        log_error(c, "instantiation failed: no resource directory (given %s)", location ? location : "nothing");
        return NULL;
    }
    const char *forced = getenv("MGRS_FMU_OUT_OF_PROCESS");
    if (forced && strcmp(forced, "1") == 0)
        return remote_instantiate(c, token, resources, fmi_version, logging_on, "MGRS_FMU_OUT_OF_PROCESS=1 is set");
    int foreign = 0;
    pthread_mutex_lock(&python_lock);
    int ready = python_ready;
    if (!ready) {
        int held = process_lock();
        ready = start_python(resources, why, sizeof why, &foreign);
        if (held >= 0) close(held);
    }
    pthread_mutex_unlock(&python_lock);
    if (!ready && foreign) return remote_instantiate(c, token, resources, fmi_version, logging_on, why);
    if (!ready) {
        log_error(c, "instantiation failed: %s", why);
        return NULL;
    }
    record_value(resources, "bundle", bundle, sizeof bundle);
    GIL_BEGIN;
    PyObject *path = py.SysGetObject("path"); /* borrowed */
    PyObject *dir = py.UnicodeFromString(resources);
    if (path && dir && py.SequenceContains(path, dir) == 0) py.ListInsert(path, 0, dir);
    if (dir) py.DecRef(dir);
    PyObject *module = bundle[0] ? py.ImportModule(bundle) : NULL;
    PyObject *obj = NULL;
    if (module) {
        obj = py.CallMethod(module, "instantiate", "sssiii", c->name, token ? token : "", resources, fmi_version,
                            logging_on ? 1 : 0, python_started);
        py.DecRef(module);
    }
    if (!obj) {
        char text[4096] = "no bundle named in mgrs_python.txt";
        if (bundle[0]) exception_text(text, sizeof text);
        log_error(c, "instantiation failed: %s", text);
    } else {
        c->obj = obj;
        /* the bundle refuses with a reason: an Instance that failed holds it */
        PyObject *failure = py.GetAttrString(obj, "failure");
        int failed = failure && py.ObjectIsTrue(failure) == 1;
        /* or it cannot run in this interpreter (other builds of its packages): out of process */
        PyObject *elsewhere = failed ? NULL : py.GetAttrString(obj, "out_of_process");
        if (elsewhere && py.ObjectIsTrue(elsewhere) == 1) {
            const char *text = py.UnicodeAsUTF8(elsewhere);
            snprintf(why, sizeof why, "%s", text ? text : "the interpreter cannot serve it");
            failed = 2;
        }
        if (elsewhere) py.DecRef(elsewhere);
        if (failed) {
            if (failed == 1) drain_log(c);
            py.DecRef(obj);
            c->obj = NULL;
        }
        clear_error();
        if (failure) py.DecRef(failure);
        if (failed == 2) {
            GIL_END;
            return remote_instantiate(c, token, resources, fmi_version, logging_on, why);
        }
    }
    GIL_END;
    return c->obj ? c : NULL;
}

static Status do_step(Instance *c, double t, double h) {
    if (c && c->child.pid) return remote_call(c, "do_step", 1, t, h, 0);
    CHECK_INSTANCE(c);
    GIL_BEGIN;
    Status status = to_status(c, call2(c, M_DO_STEP, py.FloatFromDouble(t), py.FloatFromDouble(h)), "do_step");
    GIL_END;
    return status;
}

static Status call(Instance *c, const char *method, const char *format, ...) {
    if (c && c->child.pid) {
        va_list args;
        va_start(args, format);
        Status status;
        if (!format) {
            status = remote_call(c, method, 0, 0.0, 0.0, 0);
        } else if (strcmp(format, "dd") == 0) {
            double a = va_arg(args, double), b = va_arg(args, double);
            status = remote_call(c, method, 1, a, b, 0);
        } else {
            status = remote_call(c, method, 2, 0.0, 0.0, va_arg(args, int));
        }
        va_end(args);
        return status;
    }
    CHECK_INSTANCE(c);
    GIL_BEGIN;
    PyObject *result;
    va_list args;
    va_start(args, format);
    /* the few signatures used: none, "dd", "i" */
    if (!format) {
        result = py.CallMethod(c->obj, method, NULL);
    } else if (strcmp(format, "dd") == 0) {
        double a = va_arg(args, double), b = va_arg(args, double);
        result = py.CallMethod(c->obj, method, "dd", a, b);
    } else { /* "i" */
        int a = va_arg(args, int);
        result = py.CallMethod(c->obj, method, "i", a);
    }
    va_end(args);
    Status status = to_status(c, result, method);
    GIL_END;
    return status;
}

static void free_instance(Instance *c) {
    if (c && c->child.pid) { remote_free(c); free(c); return; }
    if (!c) return;
    if (c->obj && python_ready) {
        GIL_BEGIN;
        PyObject *done = py.CallMethod(c->obj, "free", NULL);
        if (done) py.DecRef(done);
        else clear_error();
        py.DecRef(c->obj);
        if (c->strings) py.DecRef(c->strings);
        for (int k = 0; k < REF_SLOTS; k++)
            if (c->refs[k].tuple) py.DecRef(c->refs[k].tuple);
        GIL_END;
    }
    for (int k = 0; k < REF_SLOTS; k++) free(c->refs[k].vr);
    free(c);
}

/* A method's result that is a state or a status (an int): the state goes to *state (the one
 * it held released), a status or an exception is returned as such. Consumes the reference;
 * the GIL held. */
static Status take_state(Instance *c, PyObject *result, void **state, const char *call) {
    if (!result) return to_status(c, NULL, call);
    PyObject *type = py.GetAttrString(result, "__class__");
    Status status = S_OK;
    if (type == py.LongType) {
        status = to_status(c, result, call);
    } else {
        if (*state) py.DecRef((PyObject *)*state);
        *state = result;
    }
    if (type) py.DecRef(type);
    return status;
}

/* FMU states are Python objects held by this library (Instance.get_state / set_state). */
static Status get_state(Instance *c, void **state) {
    if (c && c->child.pid) {
        long long id = 0;
        if (!state) { log_error(c, "no place for the FMU state given"); return S_ERROR; }
        if (*state) remote_state_op(c, "free_state", (long long)(intptr_t)*state, NULL);
        Status status = remote_state_op(c, "get_state", 0, &id);
        if (status <= S_WARNING) *state = (void *)(intptr_t)id;
        return status;
    }
    CHECK_INSTANCE(c);
    if (!state) { log_error(c, "no place for the FMU state given"); return S_ERROR; }
    Status status = S_OK;
    GIL_BEGIN;
    status = take_state(c, py.CallMethod(c->obj, "get_state", NULL), state, "get_state");
    GIL_END;
    return status;
}

static Status set_state(Instance *c, void *state) {
    if (c && c->child.pid) {
        if (!state) { log_error(c, "no FMU state given"); return S_ERROR; }
        return remote_state_op(c, "set_state", (long long)(intptr_t)state, NULL);
    }
    CHECK_INSTANCE(c);
    if (!state) { log_error(c, "no FMU state given"); return S_ERROR; }
    GIL_BEGIN;
    Status status = to_status(c, py.CallMethod(c->obj, "set_state", "(O)", (PyObject *)state), "set_state");
    GIL_END;
    return status;
}

static Status free_state(Instance *c, void **state) {
    if (c && c->child.pid && state && *state) {
        Status status = remote_state_op(c, "free_state", (long long)(intptr_t)*state, NULL);
        *state = NULL;
        return status;
    }
    if (!state || !*state) return S_OK;
    if (python_ready) {
        GIL_BEGIN;
        py.DecRef((PyObject *)*state);
        GIL_END;
    }
    *state = NULL;
    (void)c;
    return S_OK;
}

/* Serialised FMU states: the bundle's Instance.serialize_state gives the bytes of a state
 * (kept by the Instance for the next call with the same state, so the size call and the
 * copy call make them once), Instance.deserialize_state makes a state of bytes or refuses
 * them with a logged reason. */
static Status state_bytes(Instance *c, void *state, PyObject **bytes, const char *call) {
    *bytes = NULL;
    CHECK_INSTANCE(c);
    if (!state) { log_error(c, "%s: no FMU state given", call); return S_ERROR; }
    PyObject *result = py.CallMethod(c->obj, "serialize_state", "(O)", (PyObject *)state);
    char *data;
    Py_ssize_t_ n;
    if (result && py.BytesAsStringAndSize(result, &data, &n) == 0) {
        *bytes = result;
        return S_OK;
    }
    if (result) clear_error();
    return to_status(c, result, call); /* a status the Instance returned, or the exception */
}

static Status serialized_size(Instance *c, void *state, size_t *size) {
    if (c && c->child.pid) {
        if (!size || !state) { log_error(c, "SerializedFMUStateSize: no state or no place for the size given"); return S_ERROR; }
        return remote_serialize(c, (long long)(intptr_t)state, NULL, 0, size);
    }
    CHECK_INSTANCE(c);
    if (!size) { log_error(c, "SerializedFMUStateSize: no place for the size given"); return S_ERROR; }
    GIL_BEGIN;
    PyObject *bytes;
    Status status = state_bytes(c, state, &bytes, "SerializedFMUStateSize");
    if (bytes) {
        char *data;
        Py_ssize_t_ n;
        py.BytesAsStringAndSize(bytes, &data, &n);
        *size = (size_t)n;
        py.DecRef(bytes);
    }
    GIL_END;
    return status;
}

static Status serialize(Instance *c, void *state, unsigned char *out, size_t size) {
    if (c && c->child.pid) {
        if (!state || (!out && size)) { log_error(c, "SerializeFMUState: no state or no buffer given"); return S_ERROR; }
        return remote_serialize(c, (long long)(intptr_t)state, out, size, NULL);
    }
    CHECK_INSTANCE(c);
    if (!out && size) { log_error(c, "SerializeFMUState: no buffer given"); return S_ERROR; }
    GIL_BEGIN;
    PyObject *bytes;
    Status status = state_bytes(c, state, &bytes, "SerializeFMUState");
    if (bytes) {
        char *data;
        Py_ssize_t_ n;
        py.BytesAsStringAndSize(bytes, &data, &n);
        if ((size_t)n > size) {
            log_error(c, "SerializeFMUState: the buffer holds %zu bytes, the state needs %zu (ask "
                      "SerializedFMUStateSize first)", size, (size_t)n);
            status = S_ERROR;
        } else {
            memcpy(out, data, (size_t)n);
        }
        py.DecRef(bytes);
    }
    GIL_END;
    return status;
}

static Status deserialize(Instance *c, const unsigned char *data, size_t size, void **state) {
    if (c && c->child.pid) {
        long long id = 0;
        if (!state || (!data && size)) { log_error(c, "DeserializeFMUState: no bytes or no place for the state given"); return S_ERROR; }
        Status status = remote_deserialize(c, data, size, &id);
        if (status <= S_WARNING) { if (*state) remote_state_op(c, "free_state", (long long)(intptr_t)*state, NULL); *state = (void *)(intptr_t)id; }
        return status;
    }
    CHECK_INSTANCE(c);
    if (!state || (!data && size)) { log_error(c, "DeserializeFMUState: no bytes or no place for the state given"); return S_ERROR; }
    Status status = S_OK;
    GIL_BEGIN;
    PyObject *bytes = py.BytesFromStringAndSize((const char *)(data ? data : (const unsigned char *)""), (Py_ssize_t_)size);
    PyObject *result = bytes ? py.CallMethod(c->obj, "deserialize_state", "(O)", bytes) : NULL;
    if (bytes) py.DecRef(bytes);
    status = take_state(c, result, state, "DeserializeFMUState");
    GIL_END;
    return status;
}

/* ================================ FMI 2.0 ================================ */
#if MGRS_FMI_VERSION == 2

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    if (functions) c->callbacks = *functions;
    if (type != fmi2CoSimulation) {
        snprintf(c->name, sizeof c->name, "%s", name ? name : "");
        log_error(c, "instantiation failed: this FMU is for Co-Simulation only (fmi2CoSimulation), "
                  "got Model Exchange");
        free(c);
        return NULL;
    }
    if (!instantiate(name, guid, location, 2, loggingOn, c)) {
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free_instance((Instance *)c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)n; (void)categories;
    return call((Instance *)c, "set_debug_logging", "i", (int)on);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol;
    return call((Instance *)c, "setup_experiment", "dd", start, stopDefined ? stop : 1.0 / 0.0);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return call((Instance *)c, "enter_initialization", NULL); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return call((Instance *)c, "exit_initialization", NULL); }
fmi2Status fmi2Terminate(fmi2Component c) { return call((Instance *)c, "terminate", NULL); }
fmi2Status fmi2Reset(fmi2Component c) { return call((Instance *)c, "reset", NULL); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    return get_reals((Instance *)c, vr, n, value, "fmi2GetReal");
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    return get_integers((Instance *)c, vr, n, value, "fmi2GetInteger");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    return get_booleans((Instance *)c, vr, n, value, (int)sizeof(fmi2Boolean), "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    return get_strings((Instance *)c, vr, n, value, "fmi2GetString");
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    return set_reals((Instance *)c, vr, n, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    return set_integers((Instance *)c, vr, n, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    return set_booleans((Instance *)c, vr, n, value, (int)sizeof(fmi2Boolean));
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    return set_strings((Instance *)c, vr, n, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) { return get_state((Instance *)c, state); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) { return set_state((Instance *)c, state); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) { return free_state((Instance *)c, state); }

static fmi2Status unsupported(fmi2Component c, const char *what) {
    if (c) log_error((Instance *)c, "%s is not supported by this FMU", what);
    return fmi2Error;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    return serialized_size((Instance *)c, s, n);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    return serialize((Instance *)c, s, (unsigned char *)b, n);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    return deserialize((Instance *)c, (const unsigned char *)b, n, s);
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    return do_step((Instance *)c, t, h);
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep (steps are not asynchronous)"); }

static fmi2Status no_status(fmi2Component c, fmi2StatusKind s) {
    (void)s;
    return unsupported(c, "the asynchronous status functions (fmi2GetStatus…)");
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)v; return no_status(c, s); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { (void)v; return no_status(c, s); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)v; return no_status(c, s); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)v; return no_status(c, s); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)v; return no_status(c, s); }

/* ================================ FMI 3.0 ================================ */
#else

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resourcePath,
                                         fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[],
                                         size_t nRequired, fmi3InstanceEnvironment environment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)visible; (void)earlyReturnAllowed; (void)required; (void)nRequired; (void)intermediateUpdate;
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->environment = environment;
    c->log_message = logMessage;
    if (eventModeUsed) {
        snprintf(c->name, sizeof c->name, "%s", name ? name : "");
        log_error(c, "instantiation failed: this FMU has no event mode (hasEventMode is false), "
                  "expected eventModeUsed = false");
        free(c);
        return NULL;
    }
    if (!instantiate(name, token, resourcePath, 3, loggingOn, c)) {
        free(c);
        return NULL;
    }
    return c;
}

static fmi3Status unsupported(fmi3Instance c, const char *what) {
    if (c) log_error((Instance *)c, "%s is not supported by this FMU", what);
    return fmi3Error;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resourcePath,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage) {
    (void)name; (void)token; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(environment, fmi3Error, "logStatusError",
                               "instantiation failed: this FMU is for Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resourcePath,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)name; (void)token; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(environment, fmi3Error, "logStatusError",
                               "instantiation failed: this FMU is for Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free_instance((Instance *)c); }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String categories[]) {
    (void)n; (void)categories;
    return call((Instance *)c, "set_debug_logging", "i", (int)on);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stopDefined, fmi3Float64 stop) {
    (void)tolDefined; (void)tol;
    fmi3Status s = call((Instance *)c, "setup_experiment", "dd", start, stopDefined ? stop : 1.0 / 0.0);
    if (s > fmi3Warning) return s;
    fmi3Status e = call((Instance *)c, "enter_initialization", NULL);
    return e > s ? e : s;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return call((Instance *)c, "exit_initialization", NULL); }
fmi3Status fmi3Terminate(fmi3Instance c) { return call((Instance *)c, "terminate", NULL); }
fmi3Status fmi3Reset(fmi3Instance c) { return call((Instance *)c, "reset", NULL); }

fmi3Status fmi3EnterEventMode(fmi3Instance c) { return unsupported(c, "fmi3EnterEventMode (hasEventMode is false)"); }
fmi3Status fmi3EnterStepMode(fmi3Instance c) { return unsupported(c, "fmi3EnterStepMode (hasEventMode is false)"); }

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3GetFloat64 of arrays");
    return get_reals((Instance *)c, vr, n, v, "fmi3GetFloat64");
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3SetFloat64 of arrays");
    return set_reals((Instance *)c, vr, n, v);
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3GetInt32 of arrays");
    return get_integers((Instance *)c, vr, n, v, "fmi3GetInt32");
}
fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3SetInt32 of arrays");
    return set_integers((Instance *)c, vr, n, v);
}
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3GetBoolean of arrays");
    return get_booleans((Instance *)c, vr, n, v, (int)sizeof(fmi3Boolean), "fmi3GetBoolean");
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3SetBoolean of arrays");
    return set_booleans((Instance *)c, vr, n, v, (int)sizeof(fmi3Boolean));
}
fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3String v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3GetString of arrays");
    return get_strings((Instance *)c, vr, n, v, "fmi3GetString");
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3String v[], size_t nv) {
    if (nv != n) return unsupported(c, "fmi3SetString of arrays");
    return set_strings((Instance *)c, vr, n, v);
}

/* The types this FMU has no variable of: every value reference is unknown. */
#define NO_TYPE(name, T)                                                                          \
    fmi3Status fmi3Get##name(fmi3Instance c, const fmi3ValueReference vr[], size_t n, T v[], size_t nv) { \
        (void)vr; (void)v; (void)nv;                                                              \
        return n ? unsupported(c, "fmi3Get" #name " (no variable of that type)") : fmi3OK;        \
    }                                                                                             \
    fmi3Status fmi3Set##name(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const T v[], size_t nv) { \
        (void)vr; (void)v; (void)nv;                                                              \
        return n ? unsupported(c, "fmi3Set" #name " (no variable of that type)") : fmi3OK;        \
    }
NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[], fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    return n ? unsupported(c, "fmi3GetBinary (no Binary variable)") : fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
                         const fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    return n ? unsupported(c, "fmi3SetBinary (no Binary variable)") : fmi3OK;
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "fmi3GetClock (no clock)") : fmi3OK;
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "fmi3SetClock (no clock)") : fmi3OK;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n; return unsupported(c, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t e[], fmi3ValueReference i[],
                                       size_t x[], fmi3DependencyKind k[], size_t n) {
    (void)vr; (void)e; (void)i; (void)x; (void)k; (void)n;
    return unsupported(c, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) { return get_state((Instance *)c, state); }
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) { return set_state((Instance *)c, state); }
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) { return free_state((Instance *)c, state); }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *n) {
    return serialized_size((Instance *)c, s, n);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n) {
    return serialize((Instance *)c, s, (unsigned char *)b, n);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s) {
    return deserialize((Instance *)c, (const unsigned char *)b, n, s);
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                        fmi3Float64 o[], size_t no) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)o; (void)no;
    return unsupported(c, "fmi3GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
                                    fmi3Float64 o[], size_t no) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)o; (void)no;
    return unsupported(c, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) { return unsupported(c, "fmi3EnterConfigurationMode (no structural parameter)"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) { return unsupported(c, "fmi3ExitConfigurationMode (no structural parameter)"); }

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[],
                                  fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)i; (void)q; return unsupported(c, "fmi3GetIntervalDecimal (no clock)");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 i[],
                                   fmi3UInt64 r[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)i; (void)r; (void)q; return unsupported(c, "fmi3GetIntervalFraction (no clock)");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return unsupported(c, "fmi3GetShiftDecimal (no clock)");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 s[], fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)s; (void)r; return unsupported(c, "fmi3GetShiftFraction (no clock)");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[]) {
    (void)vr; (void)n; (void)i; return unsupported(c, "fmi3SetIntervalDecimal (no clock)");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 i[],
                                   const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)i; (void)r; return unsupported(c, "fmi3SetIntervalFraction (no clock)");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return unsupported(c, "fmi3SetShiftDecimal (no clock)");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 s[],
                                const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)s; (void)r; return unsupported(c, "fmi3SetShiftFraction (no clock)");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) { return unsupported(c, "fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d, fmi3Boolean *e,
                                    fmi3Boolean *f, fmi3Float64 *g) {
    (void)a; (void)b; (void)d; (void)e; (void)f; (void)g; return unsupported(c, "fmi3UpdateDiscreteStates");
}

/* Model Exchange functions: this FMU is Co-Simulation only. */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return unsupported(c, "fmi3EnterContinuousTimeMode"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean a, fmi3Boolean *b, fmi3Boolean *d) {
    (void)a; (void)b; (void)d; return unsupported(c, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { (void)t; return unsupported(c, "fmi3SetTime"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(c, "fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(c, "fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(c, "fmi3GetEventIndicators");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(c, "fmi3GetContinuousStates");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    (void)x; (void)n; return unsupported(c, "fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    if (n) *n = 0;
    (void)c; return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    if (n) *n = 0;
    (void)c; return fmi3OK;
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 o[],
                                    fmi3Float64 v[], size_t nv) {
    (void)vr; (void)n; (void)o; (void)v; (void)nv;
    return unsupported(c, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior, fmi3Boolean *eventNeeded,
                      fmi3Boolean *terminate, fmi3Boolean *earlyReturn, fmi3Float64 *lastTime) {
    (void)noSetPrior;
    fmi3Status s = do_step((Instance *)c, t, h);
    if (eventNeeded) *eventNeeded = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastTime) *lastTime = s <= fmi3Warning ? t + h : t;
    return s;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference vr, fmi3Float64 t) {
    (void)vr; (void)t; return unsupported(c, "fmi3ActivateModelPartition (no Scheduled Execution)");
}

#endif
