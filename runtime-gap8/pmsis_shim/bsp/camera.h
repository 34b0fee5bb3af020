/* Shim of the GAP SDK header: see ../pmsis.h and camera/himax.h. */
#include "camera/himax.h"
