/* Shim of the GAP SDK header: see ../../pmsis.h. */
#include "pmsis.h"
