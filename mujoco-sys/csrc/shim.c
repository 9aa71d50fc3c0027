// See shim.h. The thread-local hooks below are exported by libmujoco 2.2.2 but not declared in
// its installed headers; MuJoCo's own Python bindings use them the same way.
#include "shim.h"

#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void (*csa_msg_fn)(const char*);
extern void _mjPRIVATE__set_tls_error_fn(csa_msg_fn h);
extern csa_msg_fn _mjPRIVATE__get_tls_error_fn(void);
extern void _mjPRIVATE__set_tls_warning_fn(csa_msg_fn h);
extern csa_msg_fn _mjPRIVATE__get_tls_warning_fn(void);

#define CSA_MSG_LEN 1024

static _Thread_local jmp_buf* tls_jmp = NULL;
static _Thread_local char tls_error[CSA_MSG_LEN];
static _Thread_local char tls_warning[CSA_MSG_LEN];
static _Thread_local int tls_warning_count = 0;

static void copy_msg(char* dst, const char* msg) {
  strncpy(dst, msg ? msg : "(null)", CSA_MSG_LEN - 1);
  dst[CSA_MSG_LEN - 1] = '\0';
}

static void on_error(const char* msg) {
  copy_msg(tls_error, msg);
  if (tls_jmp) {
    longjmp(*tls_jmp, 1);
  }
  // Unguarded call: MuJoCo requires that this handler never returns, and there is no frame to
  // return to. Every MuJoCo call that can raise goes through a csa_* guard, so this is a bug.
  fprintf(stderr, "MuJoCo error outside a guarded call (a bug in mujoco-sys): %s\n", msg);
  abort();
}

static void on_warning(const char* msg) {
  copy_msg(tls_warning, msg);
  tls_warning_count++;
}

void csa_install_handlers(void) {
  mju_user_error = on_error;
  mju_user_warning = on_warning;
}

const char* csa_last_error(void) { return tls_error; }
const char* csa_last_warning(void) { return tls_warning; }
int csa_warning_count(void) { return tls_warning_count; }
void csa_clear_warnings(void) {
  tls_warning_count = 0;
  tls_warning[0] = '\0';
}

// Runs CALL with this thread's error handler pointing at a fresh jmp_buf. Guards nest: the
// previous buffer and handlers are put back on both paths.
#define CSA_GUARD(CALL)                                           \
  do {                                                            \
    jmp_buf buf;                                                  \
    jmp_buf* prev_jmp = tls_jmp;                                  \
    csa_msg_fn prev_err = _mjPRIVATE__get_tls_error_fn();         \
    csa_msg_fn prev_warn = _mjPRIVATE__get_tls_warning_fn();      \
    tls_error[0] = '\0';                                          \
    if (setjmp(buf) == 0) {                                       \
      tls_jmp = &buf;                                             \
      _mjPRIVATE__set_tls_error_fn(on_error);                     \
      _mjPRIVATE__set_tls_warning_fn(on_warning);                 \
      CALL;                                                       \
      tls_jmp = prev_jmp;                                         \
      _mjPRIVATE__set_tls_error_fn(prev_err);                     \
      _mjPRIVATE__set_tls_warning_fn(prev_warn);                  \
      return 0;                                                   \
    }                                                             \
    tls_jmp = prev_jmp;                                           \
    _mjPRIVATE__set_tls_error_fn(prev_err);                       \
    _mjPRIVATE__set_tls_warning_fn(prev_warn);                    \
    return 1;                                                     \
  } while (0)

int csa_mj_loadXML(const char* filename, const mjVFS* vfs, char* error, int error_sz,
                   mjModel** out) {
  CSA_GUARD(*out = mj_loadXML(filename, vfs, error, error_sz));
}
int csa_mj_makeEmptyFileVFS(mjVFS* vfs, const char* filename, int filesize, int* out) {
  CSA_GUARD(*out = mj_makeEmptyFileVFS(vfs, filename, filesize));
}
int csa_mj_step(const mjModel* m, mjData* d) { CSA_GUARD(mj_step(m, d)); }
int csa_mj_step1(const mjModel* m, mjData* d) { CSA_GUARD(mj_step1(m, d)); }
int csa_mj_step2(const mjModel* m, mjData* d) { CSA_GUARD(mj_step2(m, d)); }
int csa_mj_forward(const mjModel* m, mjData* d) { CSA_GUARD(mj_forward(m, d)); }
int csa_mj_resetData(const mjModel* m, mjData* d) { CSA_GUARD(mj_resetData(m, d)); }
int csa_mj_makeData(const mjModel* m, mjData** out) { CSA_GUARD(*out = mj_makeData(m)); }
int csa_mj_copyModel(const mjModel* m, mjModel** out) { CSA_GUARD(*out = mj_copyModel(NULL, m)); }
int csa_mj_copyData(mjData* dest, const mjModel* m, const mjData* src) {
  CSA_GUARD(mj_copyData(dest, m, src));
}
int csa_mj_setConst(mjModel* m, mjData* d) { CSA_GUARD(mj_setConst(m, d)); }
int csa_mj_raise_error(const char* msg) { CSA_GUARD(mju_error(msg)); }

int csa_mjv_makeScene(const mjModel* m, mjvScene* scn, int maxgeom) {
  CSA_GUARD(mjv_makeScene(m, scn, maxgeom));
}
int csa_mjv_updateScene(const mjModel* m, mjData* d, const mjvOption* opt, mjvCamera* cam,
                        mjvScene* scn) {
  CSA_GUARD(mjv_updateScene(m, d, opt, NULL, cam, mjCAT_ALL, scn));
}
int csa_mjr_makeContext(const mjModel* m, mjrContext* con, int fontscale) {
  CSA_GUARD(mjr_makeContext(m, con, fontscale));
}
int csa_mjr_setBuffer(int framebuffer, mjrContext* con) {
  CSA_GUARD(mjr_setBuffer(framebuffer, con));
}
int csa_mjr_render(mjrRect viewport, mjvScene* scn, const mjrContext* con) {
  CSA_GUARD(mjr_render(viewport, scn, con));
}
int csa_mjr_readPixels(unsigned char* rgb, float* depth, mjrRect viewport,
                       const mjrContext* con) {
  CSA_GUARD(mjr_readPixels(rgb, depth, viewport, con));
}
