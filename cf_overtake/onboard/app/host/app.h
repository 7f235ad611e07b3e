#include "cfo_host_firmware.h"
