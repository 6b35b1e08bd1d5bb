/*
 * Copyright 2026 The wrist_fes authors
 * SPDX-License-Identifier: Apache-2.0
 *
 * Prints the ScienceMode4 byte examples of test/protocol/test_sciencemode4.py, built
 * by Hasomed's ScienceMode4 C library (github ScienceMode/ScienceMode4_c_library,
 * commit 0cb1201): its packet builders smpt_build_cmd, smpt_build_ack,
 * smpt_build_ml_init, smpt_build_ml_update, smpt_build_ml_get_current_data,
 * smpt_build_ml_get_current_data_ack, smpt_build_get_stim_status_ack,
 * smpt_build_get_device_id_ack and smpt_build_get_extended_version_ack.
 * None of that library is part of wrist_fes; build it next to this file:
 *
 *   cmake -S ScienceMode4_c_library -B build && make -C build smpt
 *   gcc -o examples sciencemode4_examples.c $(find ScienceMode4_c_library/ScienceMode_Library/include \
 *       -type d | sed 's/^/-I/') build/libsmpt.a -lm && ./examples
 */
#include <stdio.h>
#include <string.h>
#include "smpt_definitions.h"
#include "smpt_packet_general.h"
#include "smpt_packet_server.h"
#include "smpt_packet_client.h"
#include "smpt_ml_packet_client.h"
#include "smpt_ml_packet_server.h"
#include "smpt_ml_definitions_data_types.h"

static uint8_t buf[Smpt_Limit_Max_Packet_Size];

static void show(const char *name, uint32_t n)
{
    uint32_t i;
    printf("%s:", name);
    for (i = 0; i < n; i++) printf(" %02x", buf[i]);
    printf("\n");
}

static void cmd(const char *name, uint16_t number, uint8_t pn)
{
    Smpt_cmd c; c.command_number = number; c.packet_number = pn;
    memset(buf, 0, sizeof buf);
    show(name, smpt_build_cmd(buf, sizeof buf, &c));
}

static void ack(const char *name, uint16_t number, uint8_t pn, Smpt_Result r)
{
    Smpt_ack a; a.command_number = number; a.packet_number = pn; a.result = r;
    memset(buf, 0, sizeof buf);
    show(name, smpt_build_ack(buf, sizeof buf, &a));
}

static void update(const char *name, uint8_t pn, int ch, float period, uint16_t pw, float ma,
                   int npoints, uint8_t ramp)
{
    Smpt_ml_update u; int i;
    smpt_clear_ml_update(&u);
    u.packet_number = pn;
    u.enable_channel[ch] = true;
    u.channel_config[ch].ramp = ramp;
    u.channel_config[ch].period = period;
    u.channel_config[ch].number_of_points = npoints;
    for (i = 0; i < npoints; i++) {
        u.channel_config[ch].points[i].time = pw;
        u.channel_config[ch].points[i].current = (i % 2 == 0) ? ma : -ma;
    }
    memset(buf, 0, sizeof buf);
    show(name, smpt_build_ml_update(buf, sizeof buf, &u));
}

int main(void)
{
    Smpt_ml_init init; Smpt_ml_get_current_data gcd; Smpt_ml_get_current_data_ack gack;
    Smpt_get_stim_status_ack ss; Smpt_get_device_id_ack id; Smpt_get_extended_version_ack ev;

    cmd("get_stim_status pn1", Smpt_Cmd_Get_Stim_Status, 1);
    cmd("get_device_id pn2", Smpt_Cmd_Get_Device_Id, 2);
    cmd("get_extended_version pn3", Smpt_Cmd_Get_Extended_Version, 3);
    cmd("ml_stop pn5", Smpt_Cmd_Ml_Stop, 5);
    cmd("ml_stop pn60", Smpt_Cmd_Ml_Stop, 60);

    smpt_clear_ml_init(&init); init.packet_number = 4; init.stop_all_channels_on_error = true;
    memset(buf, 0, sizeof buf); show("ml_init stop_all pn4", smpt_build_ml_init(buf, sizeof buf, &init));
    smpt_clear_ml_init(&init); init.packet_number = 0; init.stop_all_channels_on_error = false;
    memset(buf, 0, sizeof buf); show("ml_init continue pn0", smpt_build_ml_init(buf, sizeof buf, &init));

    update("ml_update ch1 20ms 250us +-25mA pn6", 6, 0, 20.0f, 250, 25.0f, 2, 0);
    update("ml_update ch1 20ms 250us +-0mA pn7", 7, 0, 20.0f, 250, 0.0f, 2, 0);
    update("ml_update ch3 25ms 100us +-12.5mA ramp3 pn60", 60, 2, 25.0f, 100, 12.5f, 2, 3);
    update("ml_update ch8 20ms 350us +-25mA pn9", 9, 7, 20.0f, 350, 25.0f, 2, 0);

    smpt_clear_ml_get_current_data(&gcd); gcd.packet_number = 8; gcd.data_selection = Smpt_Ml_Data_Channels;
    memset(buf, 0, sizeof buf); show("ml_get_current_data channels pn8", smpt_build_ml_get_current_data(buf, sizeof buf, &gcd));

    smpt_clear_ml_get_current_data_ack(&gack); gack.packet_number = 8; gack.result = Smpt_Result_Successful;
    gack.data_selection = Smpt_Ml_Data_Channels; gack.channel_data.stimulation_state[0] = Smpt_Ml_Stimulation_Running;
    memset(buf, 0, sizeof buf); show("ml_get_current_data_ack ch1 running pn8", smpt_build_ml_get_current_data_ack(buf, sizeof buf, &gack));
    smpt_clear_ml_get_current_data_ack(&gack); gack.packet_number = 9; gack.result = Smpt_Result_Successful;
    gack.data_selection = Smpt_Ml_Data_Channels; gack.channel_data.channel_state[0] = Smpt_Ml_Channel_State_Electrode_Error;
    gack.channel_data.channel_state[3] = Smpt_Ml_Channel_State_Timeout_Error;
    gack.channel_data.channel_state[6] = Smpt_Ml_Channel_State_Low_Current_Error;
    gack.channel_data.stimulation_state[1] = Smpt_Ml_Stimulation_Running;
    memset(buf, 0, sizeof buf); show("ml_get_current_data_ack ch1 electrode ch4 timeout ch7 lowcurrent ch2 running pn9", smpt_build_ml_get_current_data_ack(buf, sizeof buf, &gack));

    ack("ml_init_ack ok pn4", Smpt_Cmd_Ml_Init_Ack, 4, Smpt_Result_Successful);
    ack("ml_update_ack ok pn6", Smpt_Cmd_Ml_Update_Ack, 6, Smpt_Result_Successful);
    ack("ml_update_ack parameter_error pn6", Smpt_Cmd_Ml_Update_Ack, 6, Smpt_Result_Parameter_Error);
    ack("ml_update_ack not_initialized pn7", Smpt_Cmd_Ml_Update_Ack, 7, Smpt_Result_Not_Initialized_Error);
    ack("ml_stop_ack ok pn5", Smpt_Cmd_Ml_Stop_Ack, 5, Smpt_Result_Successful);
    ack("general_error transfer pn0", Smpt_Cmd_General_Error, 0, Smpt_Result_Transfer_Error);
    ack("unknown_cmd pn11", Smpt_Cmd_Unknown_Cmd, 11, Smpt_Result_Invalid_Cmd_Error);

    memset(&ss, 0, sizeof ss); ss.packet_number = 1; ss.result = Smpt_Result_Successful;
    ss.stim_status = Smpt_Stim_Status_Uninitialized; ss.high_voltage_level = Smpt_High_Voltage_Off;
    memset(buf, 0, sizeof buf); show("get_stim_status_ack uninitialized hv_off pn1", smpt_build_get_stim_status_ack(buf, sizeof buf, &ss));
    ss.stim_status = Smpt_Stim_Status_Ml_Running; ss.high_voltage_level = Smpt_High_Voltage_150V; ss.packet_number = 12;
    memset(buf, 0, sizeof buf); show("get_stim_status_ack ml_running hv150 pn12", smpt_build_get_stim_status_ack(buf, sizeof buf, &ss));

    memset(&id, 0, sizeof id); id.packet_number = 2; id.result = Smpt_Result_Successful;
    memcpy(id.device_id, "VIRTUALP24", 10);
    memset(buf, 0, sizeof buf); show("get_device_id_ack VIRTUALP24 pn2", smpt_build_get_device_id_ack(buf, sizeof buf, &id));

    memset(&ev, 0, sizeof ev); ev.packet_number = 3; ev.result = Smpt_Result_Successful;
    ev.uc_version.fw_version.major = 1; ev.uc_version.fw_version.minor = 2; ev.uc_version.fw_version.revision = 3;
    ev.uc_version.smpt_version.major = 4; ev.uc_version.smpt_version.minor = 0; ev.uc_version.smpt_version.revision = 0;
    ev.fw_hash = 0x1a2b3c4d; ev.fw_hash_type = Smpt_Fw_Hash_Type_Git; ev.fw_hash_state = Smpt_Fw_Hash_State_Valid;
    memset(buf, 0, sizeof buf); show("get_extended_version_ack fw1.2.3 smpt4.0.0 hash1a2b3c4d git valid pn3", smpt_build_get_extended_version_ack(buf, sizeof buf, &ev, Smpt_Cmd_Get_Extended_Version_Ack));
    return 0;
}
