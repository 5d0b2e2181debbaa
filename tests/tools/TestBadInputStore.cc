// Issue 34: bad input, round 3 (this file's part of it).
#include "ToolRun.h"
