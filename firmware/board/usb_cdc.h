/* A minimal USB CDC-ACM device on the STM32F405's OTG_FS core (PA11/PA12).
 *
 * One virtual serial port: bulk OUT EP1 (host -> device), bulk IN EP1
 * (device -> host), interrupt IN EP2 (the ACM notification endpoint, never
 * used), 64-byte packets. Written for this project from RM0090 section 34
 * (OTG_FS programming model, slave mode, no DMA), USB 2.0 chapter 9 and the
 * CDC 1.2 / PSTN 1.2 class specifications. It compiles and links; it has NOT
 * enumerated on hardware (no board here, and QEMU does not model OTG_FS):
 * firmware/README.md lists what to check first on the bench.
 *
 * Byte streams: usb_cdc_write() queues into a ring the OTG interrupt drains;
 * usb_cdc_read() takes what the interrupt stored. Both are for the main loop
 * only (one producer, one consumer per ring).
 */
#ifndef USB_CDC_H
#define USB_CDC_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

void usb_cdc_init(void);

/* Queue all len bytes, or none (false) when the ring lacks room: a frame is
 * never sent in part. */
bool usb_cdc_write(const uint8_t *data, size_t len);

/* Free room in the transmit ring [bytes]. */
size_t usb_cdc_write_room(void);

/* Up to max received bytes; returns how many. */
size_t usb_cdc_read(uint8_t *data, size_t max);

/* The host has configured the device (SET_CONFIGURATION). */
bool usb_cdc_configured(void);

#endif /* USB_CDC_H */
