// A tiny C shim around MuJoCo 2.2.2 calls that can reach mju_error.
//
// Each csa_* function runs one MuJoCo call under setjmp with a thread-local error handler that
// longjmps back, so an mju_error becomes a return code and a message instead of exit(1).
// Rust cannot call setjmp itself: the frame must live here, with no Rust frames between it and
// the longjmp. Every guarded function returns 0 on success and 1 when MuJoCo raised an error;
// the message is then available from csa_last_error().
#ifndef CSA_SHIM_H
#define CSA_SHIM_H

#include <mujoco/mujoco.h>

// Installs the process-wide fallback handlers once (idempotent). Warnings are recorded per
// thread instead of being printed and logged to MUJOCO_LOG.TXT.
void csa_install_handlers(void);

// The message of the last MuJoCo error on this thread ("" if none).
const char* csa_last_error(void);

// The last MuJoCo warning text on this thread and how many have been seen since the last
// csa_clear_warnings().
const char* csa_last_warning(void);
int csa_warning_count(void);
void csa_clear_warnings(void);

// mj_loadXML has its own guard for compile errors; this one also covers parse-time paths.
// Known hazard: an mju_error raised inside MuJoCo's C++ parser outside its own handler (an
// allocation failure) would longjmp over C++ frames, leaking the model under construction.
int csa_mj_loadXML(const char* filename, const mjVFS* vfs, char* error, int error_sz,
                   mjModel** out);
int csa_mj_makeEmptyFileVFS(mjVFS* vfs, const char* filename, int filesize, int* out);
int csa_mj_step(const mjModel* m, mjData* d);
int csa_mj_step1(const mjModel* m, mjData* d);
int csa_mj_step2(const mjModel* m, mjData* d);
int csa_mj_forward(const mjModel* m, mjData* d);
int csa_mj_resetData(const mjModel* m, mjData* d);
int csa_mj_makeData(const mjModel* m, mjData** out);
int csa_mj_copyModel(const mjModel* m, mjModel** out);
int csa_mj_copyData(mjData* dest, const mjModel* m, const mjData* src);
int csa_mj_setConst(mjModel* m, mjData* d);
int csa_mj_raise_error(const char* msg);

int csa_mjv_makeScene(const mjModel* m, mjvScene* scn, int maxgeom);
int csa_mjv_updateScene(const mjModel* m, mjData* d, const mjvOption* opt, mjvCamera* cam,
                        mjvScene* scn);
int csa_mjr_makeContext(const mjModel* m, mjrContext* con, int fontscale);
int csa_mjr_setBuffer(int framebuffer, mjrContext* con);
int csa_mjr_render(mjrRect viewport, mjvScene* scn, const mjrContext* con);
int csa_mjr_readPixels(unsigned char* rgb, float* depth, mjrRect viewport,
                       const mjrContext* con);

// Headless EGL: one OpenGL context with no surface, on Mesa's surfaceless platform if it
// initialises, else on the first EGL device. Returns an opaque handle or NULL with a message in err.
typedef struct csa_egl csa_egl;
csa_egl* csa_egl_create(char* err, int err_sz);
int csa_egl_make_current(csa_egl* egl, char* err, int err_sz);
int csa_egl_is_current(const csa_egl* egl);
const char* csa_egl_renderer_string(void);
void csa_egl_destroy(csa_egl* egl);

#endif
