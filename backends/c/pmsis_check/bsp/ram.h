/* Stand-in for the GAP SDK header: see ../pmsis.h. */
#include "pmsis.h"
