// Headless EGL context creation for the renderer (see shim.h). No X server, no surface: MuJoCo
// renders into its own offscreen framebuffer object.
#include "shim.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <stdio.h>
#include <stdlib.h>

#ifndef EGL_PLATFORM_SURFACELESS_MESA
#define EGL_PLATFORM_SURFACELESS_MESA 0x31DD
#endif

struct csa_egl {
  EGLDisplay display;
  EGLContext context;
};

static EGLDisplay try_device_display(void) {
  PFNEGLQUERYDEVICESEXTPROC query_devices =
      (PFNEGLQUERYDEVICESEXTPROC)eglGetProcAddress("eglQueryDevicesEXT");
  PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display =
      (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
  if (!query_devices || !get_platform_display) return EGL_NO_DISPLAY;
  EGLDeviceEXT devices[16];
  EGLint n = 0;
  if (!query_devices(16, devices, &n)) return EGL_NO_DISPLAY;
  for (EGLint i = 0; i < n; i++) {
    EGLDisplay dpy = get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], NULL);
    if (dpy != EGL_NO_DISPLAY && eglInitialize(dpy, NULL, NULL)) return dpy;
  }
  return EGL_NO_DISPLAY;
}

static EGLDisplay try_surfaceless_display(void) {
  PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display =
      (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
  if (!get_platform_display) return EGL_NO_DISPLAY;
  EGLDisplay dpy = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
  if (dpy != EGL_NO_DISPLAY && eglInitialize(dpy, NULL, NULL)) return dpy;
  return EGL_NO_DISPLAY;
}

csa_egl* csa_egl_create(char* err, int err_sz) {
  EGLDisplay dpy = try_surfaceless_display();
  if (dpy == EGL_NO_DISPLAY) dpy = try_device_display();
  if (dpy == EGL_NO_DISPLAY) {
    snprintf(err, err_sz,
             "no EGL display: neither Mesa's surfaceless platform nor an EGL device "
             "initialised (EGL error 0x%x); install libegl-mesa0 and libgl1-mesa-dri",
             eglGetError());
    return NULL;
  }
  static const EGLint config_attribs[] = {EGL_RED_SIZE,        8,
                                          EGL_GREEN_SIZE,      8,
                                          EGL_BLUE_SIZE,       8,
                                          EGL_ALPHA_SIZE,      8,
                                          EGL_DEPTH_SIZE,      24,
                                          EGL_STENCIL_SIZE,    8,
                                          EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT,
                                          EGL_SURFACE_TYPE,    0,
                                          EGL_NONE};
  EGLConfig config;
  EGLint n_config = 0;
  if (!eglChooseConfig(dpy, config_attribs, &config, 1, &n_config) || n_config < 1) {
    snprintf(err, err_sz, "eglChooseConfig found no RGBA8/depth24 OpenGL config (EGL error 0x%x)",
             eglGetError());
    return NULL;
  }
  if (!eglBindAPI(EGL_OPENGL_API)) {
    snprintf(err, err_sz, "eglBindAPI(EGL_OPENGL_API) failed (EGL error 0x%x)", eglGetError());
    return NULL;
  }
  EGLContext ctx = eglCreateContext(dpy, config, EGL_NO_CONTEXT, NULL);
  if (ctx == EGL_NO_CONTEXT) {
    snprintf(err, err_sz, "eglCreateContext failed (EGL error 0x%x)", eglGetError());
    return NULL;
  }
  // Error paths leave the display initialised: EGL shares it per process, and other threads'
  // renderers may be using it.
  csa_egl* egl = (csa_egl*)malloc(sizeof(csa_egl));
  if (!egl) {
    snprintf(err, err_sz, "out of memory");
    eglDestroyContext(dpy, ctx);
    return NULL;
  }
  egl->display = dpy;
  egl->context = ctx;
  return egl;
}

int csa_egl_make_current(csa_egl* egl, char* err, int err_sz) {
  if (!eglMakeCurrent(egl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, egl->context)) {
    snprintf(err, err_sz, "eglMakeCurrent failed (EGL error 0x%x)", eglGetError());
    return 1;
  }
  return 0;
}

int csa_egl_is_current(const csa_egl* egl) { return eglGetCurrentContext() == egl->context; }

// glGetString through EGL, so that nothing links libGL: MuJoCo loads its GL entry points the
// same way.
#define CSA_GL_RENDERER 0x1F01
typedef const unsigned char* (*csa_gl_get_string_fn)(unsigned int);

const char* csa_egl_renderer_string(void) {
  csa_gl_get_string_fn get_string = (csa_gl_get_string_fn)eglGetProcAddress("glGetString");
  const unsigned char* s = get_string ? get_string(CSA_GL_RENDERER) : NULL;
  return s ? (const char*)s : "";
}

void csa_egl_destroy(csa_egl* egl) {
  if (!egl) return;
  if (eglGetCurrentContext() == egl->context) {
    eglMakeCurrent(egl->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
  }
  eglDestroyContext(egl->display, egl->context);
  // The display is shared per process by EGL; terminating it would break other threads'
  // contexts, so it is left initialised.
  free(egl);
}
