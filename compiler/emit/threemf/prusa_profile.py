"""PrusaSlicer 2.5's stock printer profile "Original Prusa i3 MK3S & MK3S+ MMU2S"
(PrusaResearch.ini, its ``inherits`` chain resolved), as the PrusaSlicer project carries it.

Values are in PrusaSlicer's config syntax (``\\n`` for a new line).  prusa.py sets the
bed, print height, nozzles and colours itself (``PRINTER_SHAPE``) and the per-extruder
lists to one entry per slot.  Regenerate by resolving the profile's ``inherits`` in
/usr/share/PrusaSlicer/profiles/PrusaResearch.ini (PrusaSlicer 2.5.0).
"""

NAME = "Original Prusa i3 MK3S & MK3S+ MMU2S"
#: bed (x0, y0, x1, y1) mm, print height mm, number of slots (MMU2S: 5)
PRINTER_SHAPE = (0, 0, 250, 210, 210, 5)

PRINTER: dict[str, str] = {
    'before_layer_gcode': ';BEFORE_LAYER_CHANGE\\nG92 E0.0\\n;[layer_z]\\n\\n',
    'between_objects_gcode': '',
    'color_change_gcode': 'M600\\nG1 E0.4 F1500 ; prime after color change',
    'cooling_tube_length': '20',
    'cooling_tube_retraction': '40',
    'deretract_speed': '0',
    'end_gcode': (
        '{if max_layer_z < max_print_height}G1 Z{z_offset+min(max_layer_z+1, max_print_height)} F72'
        '0 ; Move print head up{endif}\\nG1 X0 Y210 F7200 ; park\\n{if max_layer_z < max_print_height'
        '}G1 Z{z_offset+min(max_layer_z+49, max_print_height)} F720 ; Move print head further up{en'
        'dif}\\n{if has_wipe_tower}\\nG1 E-15 F3000\\n{else}\\nG1 E2 F5000\\nG1 E2 F5500\\nG1 E2 F6000\\nG'
        '1 E-15 F5800\\nG1 E-20 F5500\\nG1 E10 F3000\\nG1 E-10 F3100\\nG1 E10 F3150\\nG1 E-10 F3250\\nG1 '
        'E10 F3300\\n{endif}\\n\\nM140 S0 ; turn off heatbed\\nM107 ; turn off fan\\n\\n; Unload filament'
        '\\nM702 C\\n\\nG4 ; wait\\nM221 S100 ; reset flow\\nM900 K0 ; reset LA\\n{if print_settings_id=~'
        '/.*(DETAIL @MK3|QUALITY @MK3|SOLUBLE|@0.25 nozzle MK3).*/}M907 E538 ; reset extruder motor'
        ' current{endif}\\nM104 S0 ; turn off temperature\\nM84 ; disable motors\\n'
    ),
    'extra_loading_move': '-25',
    'extruder_offset': '0x0',
    'gcode_flavor': 'marlin',
    'layer_gcode': ';AFTER_LAYER_CHANGE\\n;[layer_z]',
    'machine_limits_usage': 'emit_to_gcode',
    'machine_max_acceleration_e': '8000,8000',
    'machine_max_acceleration_extruding': '1250,1250',
    'machine_max_acceleration_retracting': '1250,1250',
    'machine_max_acceleration_x': '1000,960',
    'machine_max_acceleration_y': '1000,960',
    'machine_max_acceleration_z': '200,200',
    'machine_max_feedrate_e': '120,120',
    'machine_max_feedrate_x': '200,100',
    'machine_max_feedrate_y': '200,100',
    'machine_max_feedrate_z': '12,12',
    'machine_max_jerk_e': '4.5,4.5',
    'machine_max_jerk_x': '8,8',
    'machine_max_jerk_y': '8,8',
    'machine_max_jerk_z': '0.4,0.4',
    'machine_min_extruding_rate': '0,0',
    'machine_min_travel_rate': '0,0',
    'max_layer_height': '0.25',
    'min_layer_height': '0.07',
    'parking_pos_retraction': '85',
    'printer_model': 'MK3SMMU2S',
    'printer_notes': (
        'Don\'t remove the following keywords! These keywords are used in the "compatible printer" c'
        'ondition of the print and filament profiles to link the particular print and filament prof'
        'iles to this printer profile.\\nPRINTER_VENDOR_PRUSA3D\\nPRINTER_MODEL_MK3\\n'
    ),
    'printer_technology': 'FFF',
    'printer_variant': '0.4',
    'remaining_times': '1',
    'retract_before_travel': '1',
    'retract_before_wipe': '0%',
    'retract_layer_change': '1',
    'retract_length': '0.8',
    'retract_length_toolchange': '0',
    'retract_lift': '0.4',
    'retract_lift_above': '0',
    'retract_lift_below': '209',
    'retract_restart_extra': '0',
    'retract_restart_extra_toolchange': '0',
    'retract_speed': '35',
    'silent_mode': '1',
    'start_gcode': (
        'M862.3 P \\"[printer_model]\\" ; printer model check\\nM862.1 P[nozzle_diameter] ; nozzle dia'
        'meter check\\nM115 U3.11.0 ; tell printer latest fw version\\nG90 ; use absolute coordinates'
        '\\nM83 ; extruder relative mode\\nM104 S[first_layer_temperature] ; set extruder temp\\nM140 '
        'S[first_layer_bed_temperature] ; set bed temp\\nM190 S[first_layer_bed_temperature] ; wait '
        'for bed temp\\nM109 S[first_layer_temperature] ; wait for extruder temp\\nG28 W ; home all w'
        'ithout mesh bed level\\nG80 ; mesh bed leveling\\n\\n; Send the filament type to the MMU2.0 u'
        'nit.\\n; E stands for extruder number, F stands for filament type (0: default; 1:flex; 2: P'
        'VA)\\nM403 E0 F{"" + ((filament_type[0]=="FLEX") ? 1 : ((filament_type[0]=="PVA") ? 2 : 0))'
        '}\\nM403 E1 F{"" + ((filament_type[1]=="FLEX") ? 1 : ((filament_type[1]=="PVA") ? 2 : 0))}\\'
        'nM403 E2 F{"" + ((filament_type[2]=="FLEX") ? 1 : ((filament_type[2]=="PVA") ? 2 : 0))}\\nM'
        '403 E3 F{"" + ((filament_type[3]=="FLEX") ? 1 : ((filament_type[3]=="PVA") ? 2 : 0))}\\nM40'
        '3 E4 F{"" + ((filament_type[4]=="FLEX") ? 1 : ((filament_type[4]=="PVA") ? 2 : 0))}\\n\\n{if'
        ' not has_single_extruder_multi_material_priming}\\n;go outside print area\\nG1 Y-3 F1000\\nG1'
        ' Z0.4 F1000\\n; select extruder\\nT[initial_tool]\\n; initial load\\nG1 X55 E29 F1073\\nG1 X5 E'
        '29 F1800\\nG1 X55 E8 F2000\\nG1 Z0.3 F1000\\nG92 E0\\nG1 X240 E25 F2200\\nG1 Y-2 F1000\\nG1 X55 '
        'E25 F1400\\nG1 Z0.2 F1000\\nG1 X5 E4 F1000\\nG92 E0\\n{endif}\\n\\nM221 S{if layer_height<0.075}'
        "100{else}95{endif}\\nG92 E0\\n\\n; Don't change E values below. Excessive value can damage th"
        'e printer.\\n{if print_settings_id=~/.*(DETAIL @MK3|QUALITY @MK3|SOLUBLE).*/}M907 E430 ; se'
        't extruder motor current{endif}\\n{if print_settings_id=~/.*(SPEED @MK3|DRAFT @MK3).*/}M907'
        ' E538 ; set extruder motor current{endif}'
    ),
    'toolchange_gcode': '',
    'use_firmware_retraction': '0',
    'use_volumetric_e': '0',
    'variable_layer_height': '1',
    'wipe': '1',
    'z_offset': '0',
}
