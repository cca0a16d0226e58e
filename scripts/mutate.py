"""Mutation testing of the core algorithm modules (``make mutate``; docs/testing.md).

mutmut plants one small bug at a time (a changed operator, constant, comparison, argument...)
in the modules listed under ``[tool.mutmut] only_mutate`` of pyproject.toml and runs the tests
of ``pytest_add_cli_args_test_selection`` that reach the mutated function; a mutant the tests
do not notice *survived*. mutmut expects the package under ``src/`` (it names a mutant's module
by its path), so this script lays out a copy, ``.mutation/`` at the top of the checkout::

    .mutation/pyproject.toml        the checkout's (the [tool.mutmut] section, pytest's options)
    .mutation/src/ecat_arm_core/    ros2_ws/src/ecat_arm_core/ecat_arm_core
    .mutation/tests/                tests/conftest.py, tests/wire_app.py and tests/core
    .mutation/config/, README.md    read by the tests

runs ``mutmut run`` there (mutmut writes its mutants and results under ``.mutation/mutants/``)
and writes the report, ``reports/mutation/survivors.md`` (per module: mutants, killed, survived,
timeout, no tests, then each surviving mutant's diff) and ``reports/mutation/summary.json``.

    python scripts/mutate.py                  # fresh copy, every mutant, the report
    python scripts/mutate.py --workers 1      # mutmut's --max-children (default 2)
    python scripts/mutate.py --keep           # refresh the copy's sources and tests, keep the
                                              # results: resumes an interrupted run
    python scripts/mutate.py --keep 'ecat_arm_core.friction.*'
                                              # ... and re-test the mutants named (globs)
    python scripts/mutate.py --keep --retest-survivors
                                              # ... and re-test every survivor that is not
                                              # equivalent (after tests were added)
    python scripts/mutate.py --report         # only the report, from the last run's results
    python scripts/mutate.py --write-doc      # also rewrite the table block of docs/testing.md

A mutant listed in ``EQUIVALENT`` below behaves exactly as the original (no test can kill it);
the report counts it as survived and marks it equivalent, with the reason.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
WORK = REPO / '.mutation'
PACKAGE = REPO / 'ros2_ws' / 'src' / 'ecat_arm_core' / 'ecat_arm_core'
OUT = REPO / 'reports' / 'mutation'
DOC = REPO / 'docs' / 'testing.md'
BLOCK = 'mutation-table'

#: Surviving mutants that cannot be told from the original by any test, by mutant name: the
#: reason. A listed mutant that is killed, or no longer exists, is reported as stale.
EQUIVALENT: dict[str, str] = {
    'ecat_arm_core.metrics.x_step_info__mutmut_74':
        'peak_excess >= 0 instead of > 0: at 0 both give an overshoot of 0.0',
    'ecat_arm_core.metrics.x__overlap_correlation__mutmut_46':
        'astype(None) is astype(float64)',
    'ecat_arm_core.metrics.x_hold_at__mutmut_27':
        'no upper clip: searchsorted(side="right") - 1 is at most len(t_ref) - 1 already',
    'ecat_arm_core.metrics.x_hold_at__mutmut_32':
        'upper clip len + 1: searchsorted(side="right") - 1 is at most len(t_ref) - 1 already',
    'ecat_arm_core.metrics.x_tracking_metrics__mutmut_78':
        'an FFT twice as long: any size >= 2n - 1 gives the same linear cross-correlation',
    'ecat_arm_core.metrics.x_tracking_metrics__mutmut_83':
        'an FFT for 3n: any size >= 2n - 1 gives the same linear cross-correlation',
    'ecat_arm_core.metrics.x_tracking_metrics__mutmut_86':
        'irfft without n: the default 2 (m - 1) is the even size itself',
    'ecat_arm_core.metrics.x_tracking_metrics__mutmut_88':
        'irfft without n: the default 2 (m - 1) is the even size itself',
}
_ACTUATOR = 'ecat_arm_core.actuator.xǁFlexibleJointActuatorǁ'
EQUIVALENT.update({
    'ecat_arm_core.actuator.x_matrix_exponential__mutmut_43':
        'eye(shape[1]) of a matrix checked square is eye(shape[0])',
    'ecat_arm_core.actuator.x_matrix_exponential__mutmut_19':
        'the norm over every entry: more squarings, the same exponential to rounding (1e-15)',
    'ecat_arm_core.actuator.x_matrix_exponential__mutmut_29':
        'one squaring more: the same exponential to rounding (1e-15)',
    'ecat_arm_core.actuator.x_matrix_exponential__mutmut_50':
        'a 19th Taylor term: below rounding after the scaling to a norm of 1/4',
    **{f'{_ACTUATOR}__init____mutmut_{n}':
       'the cache of the last dt starts empty either way: nan, None or (1, ...) never match a dt'
       for n in (94, 95, 96, 97)},
    **{f'{_ACTUATOR}advance__mutmut_{n}': 'the brake flags are bools already'
       for n in (21, 23)},
    **{f'{_ACTUATOR}advance_lists__mutmut_{n}':
       'the at-rest shortcut taken less often: the sub-step loop then decides the same stick '
       'and computes the same torques'
       for n in (73, 74, 75, 80, 81, 82)},
    **{f'{_ACTUATOR}advance_lists__mutmut_{n}':
       'the initial friction is overwritten in every sub-step (there is at least one)'
       for n in (112, 113)},
    f'{_ACTUATOR}advance_lists__mutmut_142':
        'applied >= 0: break-away needs |applied| > F_s >= 0, so applied is never 0 there',
    f'{_ACTUATOR}advance_lists__mutmut_172':
        'vm >= 0: this branch has vm != 0',
    f'{_ACTUATOR}advance_lists__mutmut_191':
        'v_new / vm has the sign of v_new * vm (vm != 0 here)',
})
_PDO = 'ecat_arm_core.pdo.xǁPdoScalingǁ'
_DRIVE = 'ecat_arm_core.cia402.xǁCia402Driveǁ'
EQUIVALENT.update({
    **{f'ecat_arm_core.pdo.x__inside__mutmut_{n}':
       'the no-saturation shortcut taken less often: the saturating path gives the same counts'
       for n in (5, 6, 9)},
    **{f'{_PDO}round_finite_measurements__mutmut_{n}':
       'the no-saturation shortcut at its edges: the saturating path gives the same values'
       for n in (13, 16, 17, 20, 21, 24, 25, 28)},
    **{f'ecat_arm_core.pdo.x__saturated_count__mutmut_{n}':
       'clipping at equality: the bound is the value itself' for n in (11, 14)},
    **{f'{_PDO}round_measurements__mutmut_{n}':
       'a sign in the finiteness sum: a non-finite term keeps it non-finite' for n in (4, 5, 6)},
    **{f'{_PDO}round_measurements__mutmut_{n}':
       'on_grid dropped: rounding values on the grid is the identity (the docstring\'s claim, '
       'tested bit for bit)' for n in (19, 24)},
    **{f'{_PDO}__init____mutmut_{n}': 'writeable None is writeable False' for n in (36, 45)},
    **{f'{_PDO}__init____mutmut_{n}': 'zip of three arrays of one length by construction'
       for n in (70, 74, 75)},
    **{f'{_DRIVE}__init____mutmut_{n}': 'set by fault() before it is read' for n in (27, 28)},
    **{f'{_DRIVE}__init____mutmut_{n}': 'None instead of False: falsy the same'
       for n in (29, 34)},
    f'{_DRIVE}__init____mutmut_35':
        'Not ready to switch on is left by the first step whatever is pending, and that step '
        'recomputes it',
    f'{_DRIVE}__init____mutmut_31': '"" instead of None: no controlword equals either',
    f'{_DRIVE}fault__mutmut_3': '"" instead of None: no controlword equals either',
    f'{_DRIVE}step__mutmut_52': 'the transition number of the default row is not read',
})
_STEADY = 'ecat_arm_core.bus.xǁEthercatBusǁ_steady_cycle__mutmut_'
EQUIVALENT.update({f'{_STEADY}{n}': reason for numbers, reason in (
    ((4, 7), 'the in-range shortcut at its edge: the saturating conversion gives the same count '
             'there'),
    ((31, 32, 35, 36, 39, 40, 43),
     'the unlimited shortcut taken less often: the limiting path computes the same torques, '
     'counts and flags when nothing exceeds the limit'),
    ((47, 50, 88), 'bit 0 instead of no bit: bit 0 (ready to switch on) is set in Operation '
                   'enabled anyway, so every statusword reads the same'),
    ((51, 100), 'what the steady cycle applied is read only by a quick stop ramp, which starts '
                'after a cycle off the steady path has written it'),
    ((75, 79), 'limiting at equality: -m and m are the values themselves'),
) for n in numbers})
_BUS = 'ecat_arm_core.bus.xǁEthercatBusǁ'
EQUIVALENT.update({f'{_BUS}{function}__mutmut_{n}': reason for function, numbers, reason in (
    ('_controlword', (10, 14), 'None instead of the goal DISABLED: a goal is only ever tested '
                               'for RESET, ENABLED or QUICK_STOP, so None acts as DISABLED'),
    ('exchange_lists', (180,), 'None instead of the goal DISABLED: a goal is only ever tested '
                               'for RESET, ENABLED or QUICK_STOP, so None acts as DISABLED'),
    ('_statusword_list', (4, 7, 8), 'zip of per-drive lists of one length n by construction'),
    ('diagnostics', (64, 77, 78), 'zip of per-drive lists of one length n by construction'),
    ('enable', (7, 11, 12), 'zip of per-drive lists of one length n by construction'),
    ('reset_faults', (4, 7, 8), 'zip of per-drive lists of one length n by construction'),
    ('reset_faults', (33,), 'at most one drive drops out (dropout is one index and time), so '
                            'the list of unreachable drives joined has one name'),
    ('exchange', (18,), 'received without dtype=bool: exchange_lists reads each entry by its '
                        'truth value, which numpy\'s bool cast of a number, bool, string or '
                        'None equals'),
    ('exchange_lists', (27,), 'culprit -2 instead of -1: it is only compared with 0'),
    ('exchange_lists', (107,), 'the enabled drive\'s shortcut dropped: _controlword gives the '
                               'same 0x0F (_ENABLE_STEP of Operation enabled), goal unchanged'),
    ('exchange_lists', (129, 132), 'clipping at equality: the bound is the value itself'),
    ('exchange_lists', (159,), 'None instead of False: the acknowledge is read only as a '
                               'condition'),
    ('exchange_lists', (174,), 'None instead of False: the AL state is read only by truth '
                               'value (the diagnostics signature compares it only with its own '
                               'earlier values)'),
    ('exchange_lists', (185, 186),
     'a later culprit when drive 0 dropped out or tripped: the watchdog trips every slave in OP '
     'on the bus in one cycle (the same frames wrote them), so no drive is left to quick-stop '
     'and the culprit\'s name is never shown'),
    ('exchange_lists', (230,), 'the held target of a drive without torque is not read: it is '
                               'applied, and compared with its limit, only with torque on'),
    ('feedback_lists', (59,), 'the placeholder of a non-finite measurement is never read: its '
                              'drive keeps its previous input (zero before the first)'),
    ('__init__', (166,), 'None instead of () as the last signature: the first signature, a '
                         'tuple of 13 fields, differs from either'),
    ('__init__', (174,), 'the first cycle writes every master controlword before any is read '
                         '(only for its bit 7, after a Fault was seen)'),
    ('__init__', (177,), 'the first cycle sets every master target (the command, or 0: no '
                         'drive has been seen in Operation enabled yet) before it is sent'),
    ('__init__', (184, 186), 'what a drive applied is read only by the first cycle of a quick '
                             'stop ramp, from Operation enabled: after a cycle has written it'),
    ('__init__', (189,), 'the ramp is read only after the first cycle of a quick stop (from '
                         'Operation enabled, starting from the torque applied) has written it'),
    ('__init__', (193,), 'no drive has torque on in the first cycle, which zeroes every row in '
                         'flight before any is latched'),
    ('__init__', (215,), 'the first cycle restarts every command timer (no drive was in '
                         'Operation enabled) before a timeout reads it'),
    ('exchange_lists', (238, 242), 'limiting at equality: the bound is the value itself'),
    ('exchange_lists', (262, 266), 'the ramp at exactly one step from zero: ramp -/+ step is '
                                   '0.0 too'),
) for n in numbers})
EQUIVALENT.update({
    'ecat_arm_core.cia402.xǁCia402Driveǁquick_stop_done__mutmut_1':
        'or instead of and: _stopping is only ever True in Quick stop active, and a done stop '
        'done again changes nothing visible',
    'ecat_arm_core.cia402.xǁCia402Driveǁquick_stop_done__mutmut_6':
        '"" instead of None: no controlword equals either, so the next step re-evaluates',
    'ecat_arm_core.control.controllers.xǁAdrcǁ__init____mutmut_13':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.controllers.xǁAdrcǁ__init____mutmut_14':
        'a retune with the gains it was built with: the same gains, no b0 shift',
    'ecat_arm_core.control.controllers.xǁAdrcǁupdate__mutmut_10':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.controllers.xǁAdrcǁupdate__mutmut_11':
        'retuning every sample with unchanged gains: the same gains, no b0 shift',
    'ecat_arm_core.control.controllers.xǁPdAdrcǁ__init____mutmut_14':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.controllers.xǁPdAdrcǁ__init____mutmut_15':
        'a retune with the gains it was built with: the same gains, no b0 shift',
    'ecat_arm_core.control.controllers.xǁPdAdrcǁupdate__mutmut_10':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.controllers.xǁPdAdrcǁupdate__mutmut_11':
        'retuning every sample with unchanged gains: the same gains, no b0 shift',
    'ecat_arm_core.control.servo.xǁTorqueServoǁ_apply_pending__mutmut_70':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.servo.xǁTorqueServoǁreset__mutmut_15':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.servo.xǁTorqueServoǁreset__mutmut_19':
        'tau_f None in the reset inputs: no law reads tau_f in reset()',
    **{f'ecat_arm_core.control.servo.xǁTorqueServoǁ__init____mutmut_{n}':
       'a start flag that the first step() sets anyway (it resets a servo not started)'
       for n in (55, 57, 58, 59, 60)},
    **{f'ecat_arm_core.control.servo.xǁTorqueServoǁreset__mutmut_{n}':
       'a reset input that no law reads in reset() (they take tau, dtau_f, v_m, u_applied)'
       for n in (21, 23, 24, 25, 26, 28, 41, 42, 43, 44)},
    'ecat_arm_core.control.servo.xǁTorqueServoǁstep__mutmut_45':
        'ddtau_f None: no law reads the filtered torque acceleration',
    'ecat_arm_core.control.servo.xǁTorqueServoǁstep__mutmut_66':
        '_apply_pending() with nothing pending returns None at once',
    'ecat_arm_core.control.servo.xǁTorqueServoǁstep__mutmut_69':
        'None instead of False: falsy the same',
    'ecat_arm_core.control.controllers.xǁPidǁupdate__mutmut_19':
        'u >= 0 instead of u > 0: at u = 0 the output is within the limit, which decides first',
    'ecat_arm_core.control.controllers.xǁPidǁupdate__mutmut_22':
        'e >= 0 instead of e > 0: at e = 0 integrating adds nothing',
})

_COE = 'ecat_arm_core.coe.'
_COE_SERVER = f'{_COE}xǁCoeServerǁ'
EQUIVALENT.update({
    f'{_COE}x_decode__mutmut_7': 'codec names are case-insensitive: LATIN-1 is latin-1',
    f'{_COE}x_encode__mutmut_8': 'codec names are case-insensitive: LATIN-1 is latin-1',
    **{f'{_COE_SERVER}{function}__mutmut_{n}':
       "the message of an SdoAbort raised in the server: handle() catches it and answers "
       "with its code alone"
       for function, numbers in (('_download', (8, 10, 11, 12, 43, 45, 46, 47)),
                                 ('_download_segment', (5, 7, 8, 9, 13, 15, 16, 17, 39, 41)),
                                 ('_upload_segment', (6, 8, 9, 10, 14, 16, 17, 18)),
                                 ('handle', (63, 65)))
       for n in numbers},
    f'{_COE_SERVER}_download__mutmut_30':
        'None instead of False for complete: _store() only tests it for truth',
    f'{_COE_SERVER}_download__mutmut_90':
        'None instead of False for upload: a transfer\'s upload is only tested for truth',
    f'{_COE_SERVER}_frame__mutmut_9':
        "'<hb' for '<HB': the service word is 0x3000 and every response command byte is "
        "below 0x80 (0x00-0x1F, 0x20/0x30, 0x41-0x51, 0x60), so both pack the same bytes",
    f'{_COE_SERVER}_upload__mutmut_75':
        'complete of an upload transfer: never read (only a download stores)',
    f'{_COE_SERVER}_upload__mutmut_77':
        'size of an upload transfer: never read (the segments run until the data is out)',
    f'{_COE_SERVER}_upload_segment__mutmut_35':
        'padding a last segment of exactly 7 bytes: n = 0 and ljust(7) change nothing',
})

_ESC = 'ecat_arm_core.esc.'
_ESC_ESC = f'{_ESC}xǁEscǁ'
_SEGMENT = f'{_ESC}xǁSegmentǁ'
EQUIVALENT.update({
    **{f'{_ESC}x__writable_mask__mutmut_{n}':
       'the range runs one byte into the next rw(), which then overwrites that byte with its '
       'own bits: the same mask'
       for n in (67, 76, 145)},
    f'{_ESC_ESC}_eeprom_command__mutmut_25':
        "'<i' for the EEPROM address: an address of 2^31 or more is past the image either way; "
        'as a negative word its slice starts at len + 2 word (an image is at least 130 bytes) '
        'and stops at 2 word + 8 <= 6, so it is empty and both read 8 bytes of 0xFF',
    f'{_ESC_ESC}_eeprom_command__mutmut_58':
        "'<h' for the EEPROM status: bit 15 is never set (the master writes only bits 0 and "
        '8-10 of 0x0502, the ESC sets 0x0040 and 0x2000), so it always fits',
    f'{_ESC_ESC}_mailbox_emptied__mutmut_1':
        'None instead of False: _mailbox_in_full is only tested for truth',
    f'{_ESC_ESC}_mailbox_emptied__mutmut_13':
        'clearing the whole SM status byte instead of bit 3: the master cannot write it and '
        'the ESC sets no other bit of it',
    f'{_ESC_ESC}_mailbox_repeat__mutmut_19':
        'clearing the whole PDI control byte instead of bit 1: the master cannot write it and '
        'the ESC sets no other bit of it',
    f'{_ESC_ESC}_latch_receive_times__mutmut_36':
        "'<q' for the 64-bit receive time: now x 1e9 ns stays below 2^63 (292 years)",
    f'{_ESC_ESC}_output_written__mutmut_4':
        'setting the watchdog status byte to 0x01 instead of or-ing bit 0 in: it is read-only '
        'for the master and the ESC uses no other bit of it',
    f'{_ESC_ESC}_mailbox_put__mutmut_12':
        'setting the SM status byte to 0x08 instead of or-ing bit 3 in: the master cannot '
        'write it and the ESC sets no other bit of it',
    **{f'{_ESC_ESC}_mailbox_received__mutmut_{n}':
       "'<hh' for a mailbox error: it packs the constants 1 and 2 or 8"
       for n in (28, 52)},
    f'{_ESC_ESC}_offset__mutmut_9':
        "'<Q' for the signed offset: it is only used modulo 2^64 (the 64-bit system time) "
        'and modulo 2^32 (the difference), where both readings agree',
    f'{_ESC}x__logical_write__mutmut_1': 'None instead of False: hit is only tested for truth',
    f'{_ESC}x__logical_read__mutmut_1': 'None instead of False: hit is only tested for truth',
    f'{_ESC_ESC}_al_control__mutmut_38':
        'target <= state instead of <: a request for the current state returned before',
    f'{_ESC_ESC}_transition_check__mutmut_5':
        'target <= state instead of <: only called for a state other than the current one',
    f'{_ESC_ESC}read__mutmut_8':
        'end >= 0x1000 instead of >: a read ending at 0x1000 overlaps no SM (their areas start '
        'at 0x1000 or they are off), so the loop finds nothing',
    f'{_ESC_ESC}read__mutmut_22':
        'control & 13 instead of & 0x0C for a mailbox SM: its mode bits are 2, so bit 0 is 0',
    f'{_ESC_ESC}_sm_written__mutmut_50':
        'control & 5 instead of & 4 for a mailbox SM: its mode bits are 2, so bit 0 is 0',
    f'{_ESC_ESC}_sm_written__mutmut_52':
        'None instead of False: _mailbox_in_full is only tested for truth',
    f'{_ESC_ESC}_sm_written__mutmut_60':
        'clearing the whole SM status byte instead of bit 3: the master cannot write it and '
        'the ESC sets no other bit of it',
    f'{_ESC_ESC}_update_fmmus__mutmut_47':
        'an active FMMU of length 0 kept: its empty range never overlaps a datagram '
        '(start >= stop), so it maps nothing either way',
    **{f'{_ESC_ESC}_update_fmmus__mutmut_{n}':
       'plain is a fast path: these make (more) ranges take the slow one, Esc.read/Esc.write, '
       'which for process RAM outside the mailboxes copy the same bytes and mark the same '
       'output SM writes (no mutant makes a range over a mailbox plain)'
       for n in (52, 54, 57, 58, 59)},
    **{f'{_ESC_ESC}__init____mutmut_{n}':
       'an initial AL state, error flag or status code that _power_on() (_set_al(INIT, False, '
       '0)) overwrites before anything reads it'
       for n in (56, 57, 58, 59)},
    **{f'{_ESC_ESC}__init____mutmut_{n}':
       'an initial line position: read only by Segment.process(), after Segment() set it'
       for n in (60, 61)},
    f'{_ESC_ESC}__init____mutmut_70':
        'an initial last output write: only check_watchdog() in OP reads it, and entering OP '
        'sets it',
    f'{_ESC_ESC}__init____mutmut_73':
        'None instead of False: _mailbox_in_full is only tested for truth',
    f'{_ESC_ESC}__init____mutmut_76':
        "None instead of b'' for no last mailbox message: only tested for truth",
    **{f'{_ESC_ESC}__init____mutmut_{n}':
       'an initial SM entry that is not enabled (or one more of them): every use of _sm '
       'skips an SM that is not enabled first (and _sm_written() sets entries 0-7 only)'
       for n in (82, 83, 84, 86)},
    **{f'{_ESC_ESC}_power_on__mutmut_{n}':
       'a signed format for constants (and a divider of at most 3813) below 0x8000'
       for n in (25, 71, 83, 104, 116)},
    f'{_ESC_ESC}_update_dl_status__mutmut_26':
        "'<h' for the DL status: it is 0x5613 or 0x5A33, below 0x8000",
    f'{_ESC_ESC}check_watchdog__mutmut_21':
        'last is never None in OP (entering OP sets it), so the interval is now - last '
        'either way',
    f'{_ESC_ESC}write__mutmut_5':
        'end >= 0x1000 instead of >: a write ending at 0x1000 overlaps no SM and copies an '
        'empty slice into the process RAM',
    f'{_ESC_ESC}write__mutmut_21':
        'control & 5 instead of & 4 for a mailbox SM: its mode bits are 2, so bit 0 is 0',
    f'{_ESC_ESC}write__mutmut_41':
        'address <= 0x1000 instead of <: a write at 0x1000 hands an empty slice to '
        '_write_registers(), which touches no register then',
    f'{_SEGMENT}process__mutmut_36':
        'phase None instead of 0: only compared with _WRITE_PASS (1) and _READ_PASS (2)',
    **{f'{_ESC_ESC}_update_dl_status__mutmut_{n}':
       'a DL status constant + 1: bit 0 is set by 0x0003 already'
       for n in (6, 7, 8, 13, 15, 16)},
    f'{_ESC_ESC}_update_fmmus__mutmut_4':
        'plain is a fast path: this makes ranges over process data SMs (and over mailboxes '
        'that are off) take the slow one, Esc.read/Esc.write, which copy the same bytes and '
        'mark the same output SM writes there',
    f'{_ESC_ESC}_system_time_written__mutmut_4':
        'a 9-byte copy of the 8-byte system time: only its bytes 0-3 are read',
    f'{_ESC_ESC}_system_time_written__mutmut_17':
        'the slice may reach byte 8 of the copy: only its bytes 0-3 are read',
    f'{_ESC_ESC}_system_time_written__mutmut_22':
        'a longer data slice (to the end of the datagram) only adds bytes after byte '
        'high - 0x0910; that is >= 4 whenever the data runs on past it, and only bytes 0-3 '
        'are read',
    f'{_ESC_ESC}_system_time_written__mutmut_28':
        'a 5th byte adds a multiple of 2^32 to the written time, which the difference '
        'taken modulo 2^32 drops',
    f'{_ESC_ESC}_system_time_written__mutmut_39':
        "'<i' for the delay: a delay of 2^31 or more differs by 2^32, which the difference "
        'taken modulo 2^32 drops',
    f'{_ESC_ESC}_system_time_written__mutmut_48':
        '- 2^31 instead of + 2^31 inside the modulo 2^32: they differ by 2^32',
})

_SII = 'ecat_arm_core.sii.'
EQUIVALENT.update({
    f'{_SII}x_parse_sii__mutmut_81': 'codec names are case-insensitive: LATIN-1 is latin-1',
    f'{_SII}xǁ_Stringsǁdata__mutmut_9': 'codec names are case-insensitive: LATIN-1 is latin-1',
    f'{_SII}x__flag__mutmut_3':
        "'XXXX' instead of '' for a missing attribute: 'xxxx' is no more in ('1', 'true')",
    f'{_SII}x__text__mutmut_11':
        "a default for an empty text that cannot be empty there: the line before raises then",
    f'{_SII}x_read_esi__mutmut_150':
        '|= 1 for an attribute that is off: details starts at COE_SDO = 0x01 there already',
    f'{_SII}x_read_esi__mutmut_165':
        'ConfigData padded to 9 bytes instead of 8: only its first 8 are unpacked (<4H)',
    f'{_SII}x_parse_sii__mutmut_91':
        "b'XXXX' as the default SYNCM data: 4 bytes hold no 8-byte SM entry either, so "
        'range(0, len - 7, 8) is empty, as for b\'\'',
    **{f'{_SII}x_parse_sii__mutmut_{n}':
       "b'XXXX' as the default PDO category: 4 bytes hold no 8-byte PDO header either, so "
       '_parse_pdos() gives (), as for b\'\''
       for n in (192, 201)},
    f'{_SII}x_build_sii__mutmut_62':
        "'<h' for the checksum word: crc8() is 0-255, which fits either way",
    f'{_SII}x_build_sii__mutmut_185':
        "signed formats for GENERAL: every value packed is below 0x80 (the string indices "
        '0-3: name, order code and group are strings 1-3; CoE details use bits 0-5; the '
        'ports word is at most 0x4444)',
})


def _without(text: str, *parts: str) -> str:
    for part in parts:
        text = text.replace(part, '')
    return text


#: Kinds of mutant that are equivalent wherever they occur: (reason, test of the removed and the
#: added line, whitespace stripped). Each applies to a one-line mutant only.
EQUIVALENT_RULES: tuple[tuple[str, Any], ...] = (
    ('dtype=float dropped: every caller passes floats (or integers of the same value), and the '
     'arithmetic that follows gives the same floats',
     lambda old, new: 'dtype=float' in old and new in (old.replace('dtype=float', 'dtype=None'),
                                                       _without(old, 'dtype=float,',
                                                                'dtype=float'))),
)


def equivalence(name: str, diff: str) -> str | None:
    """Why the mutant ``name`` (its ``diff``) is equivalent, or None."""
    if name in EQUIVALENT:
        return EQUIVALENT[name]
    lines = diff.splitlines()
    removed = [line[1:] for line in lines if line.startswith('-') and not line.startswith('---')]
    added = [line[1:] for line in lines if line.startswith('+') and not line.startswith('+++')]
    if len(removed) == len(added) == 1:
        old, new = (''.join(line.split()) for line in (removed[0], added[0]))
        for reason, applies in EQUIVALENT_RULES:
            if applies(old, new):
                return reason
    return None

#: mutmut's exit codes (mutmut.stats.status_by_exit_code) as the report's columns.
STATUS = {1: 'killed', 3: 'killed', 0: 'survived', 5: 'no tests', 33: 'no tests',
          34: 'skipped', 36: 'timeout', -24: 'timeout', 24: 'timeout', 152: 'timeout',
          255: 'timeout', 37: 'killed', None: 'not checked'}
COLUMNS = ('killed', 'timeout', 'survived', 'no tests', 'not checked', 'other')


def _copy_tree(source: Path, target: Path) -> None:
    shutil.copytree(source, target, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns('__pycache__', '*.pyc', '.hypothesis'))


def prepare(keep: bool) -> None:
    """Lay out the copy; ``keep`` leaves mutmut's results in place (its mutated files are
    regenerated for every source file newer than them: copy2 keeps the source's mtime)."""
    if not keep and WORK.exists():
        shutil.rmtree(WORK)
    (WORK / 'tests').mkdir(parents=True, exist_ok=True)
    if keep:
        for stale in (WORK / 'src', WORK / 'tests' / 'core'):
            shutil.rmtree(stale, ignore_errors=True)
    _copy_tree(PACKAGE, WORK / 'src' / 'ecat_arm_core')
    _copy_tree(REPO / 'tests' / 'core', WORK / 'tests' / 'core')
    for helper in ('conftest.py', 'wire_app.py'):  # what tests/core imports from tests/
        shutil.copy2(REPO / 'tests' / helper, WORK / 'tests' / helper)
    _copy_tree(REPO / 'config', WORK / 'config')
    for name in ('pyproject.toml', 'README.md'):
        shutil.copy2(REPO / name, WORK / name)
    if keep and (WORK / 'mutants' / 'tests' / 'core').exists():
        # mutmut copies tests/ over its own copy: a test file removed here must go there too.
        shutil.rmtree(WORK / 'mutants' / 'tests' / 'core')


def run_mutmut(workers: int, names: list[str]) -> bool:
    """``mutmut run`` in the copy; False when it did not finish (the results so far stay, and
    ``--keep`` resumes with the mutants not checked yet)."""
    # ECAT_ARM_COMPILED=0: the tests exercise the actuator's pure-Python loop, the one mutated
    # (the compiled twin is checked against it bit for bit by tests/core/test_actuator_kernel.py).
    env = dict(os.environ, ECAT_ARM_CONFIG=str(WORK / 'config'), ECAT_ARM_COMPILED='0')
    env.pop('HYPOTHESIS_PROFILE', None)  # the suite's derandomized profile (tests/conftest.py)
    mutmut = Path(sys.executable).with_name('mutmut')
    try:
        result = subprocess.run([str(mutmut), 'run', '--max-children', str(workers), *names],
                                cwd=WORK, env=env, check=False)
    except KeyboardInterrupt:
        print('mutmut run interrupted: the report shows the mutants checked so far',
              file=sys.stderr)
        return False
    if result.returncode != 0:
        print(f'mutmut run failed with exit code {result.returncode}: the report shows the '
              'mutants checked so far', file=sys.stderr)
        return False
    return True


def _module(meta: Path) -> str:
    relative = meta.relative_to(WORK / 'mutants' / 'src').with_suffix('').with_suffix('')
    return '.'.join(relative.parts)


def collect() -> dict[str, dict[str, Any]]:
    """Per module (dotted name): the status of each mutant, from mutmut's ``.meta`` files."""
    root = WORK / 'mutants' / 'src'
    if not root.is_dir():
        sys.exit('no mutmut results: run `make mutate` first')
    modules: dict[str, dict[str, Any]] = {}
    for meta in sorted(root.rglob('*.py.meta')):
        data = json.loads(meta.read_text())
        statuses = {name: STATUS.get(code, 'other')
                    for name, code in data['exit_code_by_key'].items()}
        modules[_module(meta)] = {'statuses': statuses}
    return modules


def _diffs(names: list[str]) -> dict[str, str]:
    """The unified diff of each named mutant, as ``mutmut show`` prints it."""
    if not names:
        return {}
    os.chdir(WORK)  # mutmut reads its configuration and the mutants from the working directory
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    diffs = {}
    for name in names:
        module = name.split('.x')[0]
        path = Path('src', *module.split('.')).with_suffix('.py')
        try:
            diffs[name] = get_diff_for_mutant(name, path=path)
        except Exception as exc:  # a report with one diff missing beats no report
            diffs[name] = f'(diff unavailable: {exc})'
    os.chdir(REPO)
    return diffs


def _short(name: str) -> str:
    """``ecat_arm_core.friction.xǁStribeckFrictionǁtorque__mutmut_3`` ->
    ``StribeckFriction.torque #3``."""
    local = name.rsplit('.', 1)[1]
    function, _, number = local.rpartition('__mutmut_')
    function = function.removeprefix('xǁ').removeprefix('x_').replace('ǁ', '.')
    return f'{function} #{number}'


def _order(name: str) -> tuple[str, int]:
    function, _, number = name.rpartition('__mutmut_')
    return function, int(number)


def summarise(modules: dict[str, dict[str, Any]], diffs: dict[str, str]) -> dict[str, Any]:
    """Per module: the counts, the survivors (survived or no tests) with their status, diff
    and, for an equivalent one, why."""
    rows: dict[str, dict[str, Any]] = {}
    for module, data in modules.items():
        statuses = data['statuses']
        counts = Counter(s if s in COLUMNS else 'other' for s in statuses.values())
        total = sum(counts.values())
        survivors = sorted((n for n, s in statuses.items() if s in ('survived', 'no tests')),
                           key=_order)
        reasons = {n: equivalence(n, diffs.get(n, '')) for n in survivors}
        equivalent = sum(reason is not None for reason in reasons.values())
        not_killed = counts['survived'] + counts['no tests']
        checked = total - counts['not checked']  # the shares are of what was checked
        rows[module] = {
            'mutants': total, **{c: counts[c] for c in COLUMNS},
            'equivalent': equivalent,
            'not_killed_pct': round(100.0 * not_killed / checked, 1) if checked else 0.0,
            'not_killed_non_equivalent_pct': (
                round(100.0 * (not_killed - equivalent) / checked, 1) if checked else 0.0),
            'survivors': [{'name': n, 'status': statuses[n], 'equivalent': reasons[n],
                           'diff': diffs.get(n, '')} for n in survivors],
        }
    listed = {n for data in modules.values() for n in data['statuses']}
    surviving = {s['name'] for r in rows.values() for s in r['survivors']}
    stale = sorted(n for n in EQUIVALENT if n not in listed or n not in surviving)
    return {'modules': rows, 'stale_equivalents': stale}


def table(summary: dict[str, Any]) -> str:
    """The per-module table (markdown)."""
    keys = ('mutants', 'killed', 'timeout', 'survived', 'no tests', 'equivalent',
            'not checked', 'other')
    lines = ['| module | mutants | killed | timeout | survived | no tests | of these equivalent '
             '| not checked | other | not killed, of checked | not killed, equivalent aside |',
             '|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|']
    total: Counter[str] = Counter()

    def pct(part: int, whole: int) -> str:
        return f'{100.0 * part / whole:.1f} %' if whole else '-'

    for module, row in summary['modules'].items():
        not_killed = row['survived'] + row['no tests']
        checked = row['mutants'] - row['not checked']
        lines.append(f"| {module.removeprefix('ecat_arm_core.')} | "
                     + ' | '.join(str(row[k]) for k in keys)
                     + f" | {pct(not_killed, checked)} "
                     f"| {pct(not_killed - row['equivalent'], checked)} |")
        total.update({k: row[k] for k in keys})
    not_killed = total['survived'] + total['no tests']
    checked = total['mutants'] - total['not checked']
    lines.append('| **all** | ' + ' | '.join(str(total[k]) for k in keys)
                 + f" | {pct(not_killed, checked)} "
                 f"| {pct(not_killed - total['equivalent'], checked)} |")
    return '\n'.join(lines)


def _minutes(seconds: float | None) -> str:
    return 'not measured' if seconds is None else f'{seconds / 60:.0f} min'


def report(summary: dict[str, Any], times: dict[str, float | None]) -> str:
    out = ['# Mutation testing: survivors', '',
           'Generated by `scripts/mutate.py` from mutmut\'s results (docs/testing.md). *not '
           'killed* is (survived + no tests) / mutants; an *equivalent* survivor behaves as the '
           'original for every input the code gets (the reason is given; `EQUIVALENT` and '
           '`EQUIVALENT_RULES` in the script).', '',
           f"Last full run (`make mutate`): {_minutes(times.get('full_run_s'))}; last run: "
           f"{_minutes(times.get('last_run_s'))}.", '', table(summary), '']
    if summary['stale_equivalents']:
        out += ['Listed as equivalent but not surviving (stale entries): '
                + ', '.join(f'`{n}`' for n in summary['stale_equivalents']), '']
    for module, row in summary['modules'].items():
        if not row['survivors']:
            continue
        out += [f'## {module}', '']
        for survivor in row['survivors']:
            note = f" — equivalent: {survivor['equivalent']}" if survivor['equivalent'] else ''
            out += [f"### {_short(survivor['name'])} ({survivor['status']}){note}", '',
                    f"`{survivor['name']}`", '', '```diff', survivor['diff'], '```', '']
    return '\n'.join(out)


def _one_line(diff: str) -> str:
    """``old`` -> ``new`` of a mutant's diff, whitespace squeezed, for a list."""
    lines = diff.splitlines()
    removed = ' / '.join(' '.join(line[1:].split()) for line in lines
                         if line.startswith('-') and not line.startswith('---'))
    added = ' / '.join(' '.join(line[1:].split()) for line in lines
                       if line.startswith('+') and not line.startswith('+++'))
    return f'`{removed}` → `{added}`'.replace('|', '\\|')


def survivors_list(summary: dict[str, Any]) -> str:
    """The survivors that are not equivalent, per module, one line each (markdown)."""
    out = []
    for module, row in summary['modules'].items():
        live = [s for s in row['survivors'] if not s['equivalent']]
        equivalent = len(row['survivors']) - len(live)
        head = f"- **{module.removeprefix('ecat_arm_core.')}**: {len(live)} not killed"
        head += f' (and {equivalent} equivalent)' if equivalent else ''
        out.append(head + (':' if live else '.'))
        out += [f"  - {_short(s['name'])} ({s['status']}): {_one_line(s['diff'])}"
                for s in live]
    return '\n'.join(out)


def write_doc(summary: dict[str, Any], times: dict[str, float | None]) -> None:
    text = DOC.read_text()
    block = (f'<!-- {BLOCK}:begin -->\nRun time of the last full `make mutate` here (2 workers): '
             f"{_minutes(times.get('full_run_s'))}.\n\n{table(summary)}\n\n"
             f'Survivors per module (equivalent ones in the report):\n\n'
             f'{survivors_list(summary)}\n<!-- {BLOCK}:end -->')
    pattern = re.compile(rf'<!-- {BLOCK}:begin -->.*?<!-- {BLOCK}:end -->', re.S)
    if not pattern.search(text):
        sys.exit(f'{DOC} has no {BLOCK} block')
    DOC.write_text(pattern.sub(lambda _m: block, text))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('names', nargs='*', help='mutants to (re-)test, mutmut globs')
    parser.add_argument('--workers', type=int, default=2, help='mutmut --max-children')
    parser.add_argument('--keep', action='store_true',
                        help='keep the last results; re-test only the mutants named')
    parser.add_argument('--retest-survivors', action='store_true',
                        help='with --keep: re-test the survivors that are not equivalent (after '
                             'tests were added)')
    parser.add_argument('--report', action='store_true', help='only write the report')
    parser.add_argument('--write-doc', action='store_true',
                        help='rewrite the table block of docs/testing.md')
    args = parser.parse_args(argv)
    start = time.monotonic()
    OUT.mkdir(parents=True, exist_ok=True)
    summary_path = OUT / 'summary.json'
    times: dict[str, float | None] = {'full_run_s': None, 'last_run_s': None}
    if summary_path.exists():
        previous = json.loads(summary_path.read_text())
        times.update({k: previous.get(k) for k in times})
    finished = True
    names = list(args.names)
    if args.retest_survivors:
        if not args.keep:
            parser.error('--retest-survivors needs --keep')
        modules = collect()
        survivors = [n for data in modules.values() for n, status in data['statuses'].items()
                     if status in ('survived', 'no tests')]
        diffs = _diffs(survivors)
        names += [n for n in survivors if equivalence(n, diffs[n]) is None]
        if not names:
            print('no survivor to re-test')
    if not args.report and (names or not args.retest_survivors):
        prepare(keep=args.keep)
        finished = run_mutmut(args.workers, names)
    modules = collect()
    survivors = [n for data in modules.values() for n, status in data['statuses'].items()
                 if status in ('survived', 'no tests')]
    summary = summarise(modules, _diffs(survivors))
    if not args.report:
        times['last_run_s'] = time.monotonic() - start
        if finished and not args.keep and not names:
            times['full_run_s'] = times['last_run_s']
    (OUT / 'survivors.md').write_text(report(summary, times))
    summary_path.write_text(json.dumps({**times, **summary}, indent=2, ensure_ascii=False)
                            + '\n')
    if args.write_doc:
        write_doc(summary, times)
    print(table(summary))
    print(f'report: {(OUT / "survivors.md").relative_to(REPO)}')
    return 0 if finished else 1


if __name__ == '__main__':
    sys.exit(main())
