// SPDX-License-Identifier: GPL-3.0-or-later
//
// Structs whose fields are declared once, in a list, and visited by name (the
// idea of pbrt-v4's STAT_COUNTER and Dr.Jit's DRJIT_STRUCT): the list is a
// macro LIST(X) calling X(type, name, initial value, device_only) once per
// field; TETVOL_DECLARE_FIELDS declares them and TETVOL_VISIT_FIELDS defines
// for_each_field(visit), which calls visit(name, value, device_only) in the
// list's order. The bindings export such a struct with one loop, so a field
// added to the list reaches Python with no other change. device_only: a
// measurement only the CUDA backend makes (left out of a CPU frame's stats).
#pragma once

#define TETVOL_DECLARE_FIELD_(type, name, init, device_only) type name = init;
#define TETVOL_VISIT_FIELD_(type, name, init, device_only) visit(#name, name, device_only);

#define TETVOL_DECLARE_FIELDS(LIST) LIST(TETVOL_DECLARE_FIELD_)
#define TETVOL_VISIT_FIELDS(LIST)                                   \
    template <class Visit>                                          \
    void for_each_field(Visit&& visit) const {                      \
        LIST(TETVOL_VISIT_FIELD_)                                   \
    }
